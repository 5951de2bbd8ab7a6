#!/usr/bin/env python3
"""How well can the actor copy the MILP? Behaviour cloning alone on the MILP's demonstrations.

Builds the trainer of the recommended recipe (its MILP demonstration set included), then runs only
cross-entropy steps on the demonstrations and evaluates the greedy actor on the benchmark's episode
list every ``--eval-every`` steps. It bounds what the imitation phase of training can give::

    python scripts/bc_ceiling.py --map museum --steps 2000 --out results/learner_trials/bc_museum_n2.json
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import torch

from topo_map.loader import MapError, ScenarioOverrides, load_map

from stage_planner.core.resources import package_config
from stage_planner.core.evaluate import evaluate
from stage_planner.learning.train import Trainer, teacher_record
from stage_planner.learning.train_config import TrainConfig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--map', required=True)
    ap.add_argument('--num-robots', type=int, default=None)
    ap.add_argument('--steps', type=int, default=2000, help='cross-entropy steps')
    ap.add_argument('--rows', type=int, default=512, help='demonstration rows per step')
    ap.add_argument('--lr', type=float, default=None, help='actor learning rate (default: the recipe\'s)')
    ap.add_argument('--demo-episodes', type=int, default=None,
                    help="the MILP's demonstration episodes (default: the recipe's imitation_demo_episodes)")
    ap.add_argument('--eval-every', type=int, default=250)
    ap.add_argument('--episodes', type=int, default=1000, help='episodes per evaluation (of the --eval-seed list)')
    ap.add_argument('--eval-seed', type=int, default=7,
                    help='evaluation list seed (default 7: the benchmark list; a training run selects its '
                         'checkpoints on TrainConfig.eval_seed(), printed at start)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--milp-horizon', type=int, default=None, help="the teacher's planning steps (default: the recipe's)")
    ap.add_argument('--milp-time-limit', type=float, default=None, help="the teacher's seconds per solve (default: the recipe's)")
    ap.add_argument('--out', required=True, metavar='FILE.json')
    ap.error = lambda msg: (_ for _ in ()).throw(ValueError(msg))
    try:
        a = ap.parse_args(argv)
        for name, v, low in (('--steps', a.steps, 0), ('--rows', a.rows, 1), ('--eval-every', a.eval_every, 1),
                             ('--episodes', a.episodes, 1)):
            if v < low:
                raise ValueError(f'{name} must be >= {low}, got {v}')
        if a.lr is not None and not a.lr > 0:
            raise ValueError(f'--lr must be > 0, got {a.lr}')
        cfg = TrainConfig.from_yaml(package_config('train_default.yaml'))
        over = {'map': a.map, 'num_robots': a.num_robots, 'seed': a.seed, 'imitation_rows': a.rows,
                'milp_horizon': a.milp_horizon, 'milp_time_limit': a.milp_time_limit,
                'imitation_demo_episodes': a.demo_episodes}
        cfg = TrainConfig.from_dict({k: v for k, v in over.items() if v is not None}, cfg).validate()
        topo = load_map(cfg.map, ScenarioOverrides(None, cfg.num_robots, None))
    except (ValueError, MapError) as e:
        print(f'bc_ceiling.py: error: {e}', file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    t0 = time.time()
    tr = Trainer(cfg, topo)
    if a.lr is not None:
        for g in tr.opt_a.param_groups:
            g['lr'] = a.lr
    rows = len(tr.demo['teacher'])
    teacher = teacher_record(tr)
    print(f'demonstrations: {rows} rows in {time.time() - t0:.0f} s ({json.dumps(teacher)}); evaluation list '
          f'seed {a.eval_seed} (the training\'s own: {cfg.eval_seed()})', file=sys.stderr)
    curve = []
    for k in range(a.steps + 1):
        if k % a.eval_every == 0:
            with torch.no_grad():
                logp, mb = tr._demo_batch()
                acc = float((logp.argmax(-1) == mb['teacher']).float().mean())
            ev = evaluate(topo, tr.policy(), a.episodes, seed=a.eval_seed, batch=50)
            tr.actor.train()
            curve.append({'step': k, 'mean_capture_time': ev.mean_capture_time, 'ci95': ev.ci95,
                          'demo_accuracy': acc, 'wall_s': time.time() - t0})
            print(json.dumps(curve[-1]), file=sys.stderr)
            rec = {'command': 'python scripts/bc_ceiling.py ' + ' '.join(argv or sys.argv[1:]),
                   'map': topo.name, 'num_robots': len(topo.scenario.robots), 'demo_rows': rows,
                   'teacher': teacher, 'eval_seed': a.eval_seed, 'milp_horizon': cfg.milp_horizon, 'milp_time_limit': cfg.milp_time_limit, 'curve': curve}
            with open(a.out, 'w') as f:     # after every evaluation: a stopped run keeps its curve
                json.dump(rec, f, indent=1)
        if k < a.steps:
            tr._step(tr.opt_a, tr.actor, tr._imitation_ce(*tr._demo_batch()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
