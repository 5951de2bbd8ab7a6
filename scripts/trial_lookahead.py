#!/usr/bin/env python3
"""Learner trial: one-step lookahead over a base policy's rollouts (policy improvement by rollout).

At every team step of an evaluation episode, each robot in turn (the earlier robots' choices fixed,
the later ones following the base policy) scores every valid move by ``--samples`` simulated
continuations of the base policy from the team's current knowledge: unknown edges drawn from their
prior, the target's posterior propagated on the drawn graph (no capture sampled: the expected
remaining capture time is the sum of survival probabilities), and takes the move with the lowest
mean. Only the team's knowledge is used, never the episode's true statuses or target.

This measures how far one round of policy improvement moves a trained actor (or a planner) on the
benchmark's episode list; if it is far, distilling the improved policy is the learner's next step.

    python scripts/trial_lookahead.py --map office --num-robots 2 --policy policies/office/stage_n2_s0.pt \\
        --episodes 200 --samples 8 --out results/learner_trials/lookahead_office_n2.json
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

from stage_planner.core.machine import git_commit, invocation, limit_threads, machine_info
from stage_planner.core.stats import mean_ci95

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class TrialConfig:
    map: str = 'office'          # shipped map name or map file
    num_robots: int = 2          # team size N
    horizon: int = 30            # T, as in the benchmark
    policy: str = ''             # base policy: a .pt file or baseline:NAME
    episodes: int = 200          # the first K episodes of the benchmark's list (eval seed, batch)
    eval_seed: int = 7           # the benchmark's evaluation seed
    eval_batch: int = 50         # the benchmark's evaluation batch
    samples: int = 8             # simulated continuations per candidate move
    seed: int = 0                # rng of the simulated continuations
    out: str = ''                # JSON record (default: print only)


class UsageError(Exception):
    """A bad flag value (one line)."""


HELP = {
    'map': 'shipped map name or map file', 'num_robots': 'team size N', 'horizon': 'T, as in the benchmark',
    'policy': 'base policy: a checkpoint (.pt) or baseline:NAME', 'episodes': "the first K episodes of the list",
    'eval_seed': "the benchmark's evaluation seed", 'eval_batch': "the benchmark's evaluation batch",
    'samples': 'graph draws per candidate move', 'seed': 'rng of the graph draws', 'out': 'JSON record (optional)'}


def parse_config(cls, prog: str, doc: str, helps: dict, positive, argv):
    """``cls`` (a config dataclass) from ``argv``: a flag per field with its help, each field of
    ``positive`` checked >= 1; a bad value raises :class:`UsageError` (one line)."""
    p = argparse.ArgumentParser(prog=prog, description=doc.split('\n\n')[0])
    p.error = lambda msg: (_ for _ in ()).throw(UsageError(msg))
    for k, v in asdict(cls()).items():
        p.add_argument('--' + k.replace('_', '-'), type=type(v), default=v, help=helps[k])
    cfg = cls(**vars(p.parse_args(argv)))
    for k in positive:
        if getattr(cfg, k) < 1:
            raise UsageError(f'--{k.replace("_", "-")} must be >= 1, got {getattr(cfg, k)}')
    return cfg


def parse(argv) -> TrialConfig:
    cfg = parse_config(TrialConfig, 'trial_lookahead.py', __doc__, HELP,
                       ('num_robots', 'episodes', 'samples', 'eval_batch', 'horizon'), argv)
    if not cfg.policy:
        raise UsageError('--policy is required (a checkpoint or baseline:NAME)')
    return cfg


def load_done(cfg: TrialConfig) -> dict:
    """The batches an earlier run of the same config (episodes aside) wrote to ``cfg.out``, so a
    stopped run resumes and a longer run extends a shorter one; else {}."""
    try:
        with open(cfg.out) as f:
            rec = json.load(f)
    except (OSError, ValueError):
        return {}
    same = {k: v for k, v in asdict(cfg).items() if k not in ('episodes', 'out')}
    if 'capture_times' not in rec or {k: rec.get('config', {}).get(k) for k in same} != same:
        return {}
    # batch j's draws depend on j alone, so a record of fewer (or more) episodes serves its batches
    n_batches = -(-cfg.episodes // cfg.eval_batch)
    return {int(j): v for j, v in rec['capture_times'].items() if int(j) < n_batches}


def same_episodes(cfg: TrialConfig, K: int) -> dict:
    """Mean capture time of every method in results/benchmarks_raw on the same first K episodes
    (only when this trial plays the benchmark's list: its eval seed, batch and horizon)."""
    out = {}
    for path in sorted(glob.glob(os.path.join(REPO, 'results', 'benchmarks_raw', f'{cfg.map}_n{cfg.num_robots}_*.json'))):
        with open(path) as f:
            r = json.load(f)
        if (r.get('eval_seed'), r.get('eval_batch'), r.get('horizon')) == (cfg.eval_seed, cfg.eval_batch, cfg.horizon) \
                and len(r.get('capture_times') or []) >= K:
            name = r['method'] + (f'_s{r["seed"]}' if r.get('seed') is not None else '')
            out[name] = float(np.mean(r['capture_times'][:K]))
    return out


def record(cfg: TrialConfig, res: dict, n_batches: int, wall_s: float, commit: str, argv) -> dict:
    done = sorted(res)
    b, l = (np.concatenate([res[j][w] for j in done])[:cfg.episodes].astype(float) for w in ('base', 'lookahead'))
    d_mean, d_half = mean_ci95(l - b)
    return {'config': asdict(cfg), 'machine': machine_info(), 'git_commit': commit, 'wall_s': wall_s,
            'episodes_done': int(len(b)), 'complete': len(done) == n_batches,
            'base': dict(zip(('mean', 'ci95'), mean_ci95(b))), 'lookahead': dict(zip(('mean', 'ci95'), mean_ci95(l))),
            'paired_difference': {'mean': d_mean, 'ci95': d_half},
            'benchmark_methods_same_episodes': same_episodes(cfg, len(b)),
            'command': invocation('trial_lookahead.py', argv),
            'capture_times': {str(j): res[j] for j in done}}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        cfg = parse(argv)
    except UsageError as e:
        print(f'trial_lookahead.py: error: {e}', file=sys.stderr)
        return 2
    limit_threads(1)
    from topo_map.loader import MapError, ScenarioOverrides, load_map
    from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
    from stage_planner.core.evaluate import episode_seed
    from stage_planner.planners.lookahead import RolloutLookahead
    from stage_planner.registry import PolicySpecError, resolve
    try:
        topo = load_map(cfg.map, ScenarioOverrides(num_robots=cfg.num_robots, horizon=cfg.horizon))
        base = resolve(cfg.policy, topo)
    except (MapError, PolicySpecError) as e:
        print(f'trial_lookahead.py: error: {e}', file=sys.stderr)
        return 2
    planner = RolloutLookahead(topo, base, cfg.samples)
    print('trial_lookahead config: ' + json.dumps(asdict(cfg)), file=sys.stderr, flush=True)
    n_batches = -(-cfg.episodes // cfg.eval_batch)
    res = load_done(cfg)                     # batch -> {'base': [...], 'lookahead': [...]} of a resumed run
    t0, commit = time.time(), git_commit()
    for j in range(n_batches):
        if j in res:
            continue
        res[j] = {}
        for who in ('base', 'lookahead'):
            env = SearchEnv(topo, EnvConfig(batch_size=cfg.eval_batch, seed=cfg.eval_seed))
            prng = np.random.default_rng(cfg.eval_seed + 1)
            rng = np.random.default_rng([cfg.seed, j])     # per batch: a resumed run draws the same
            obs = env.reset(Scenario(seed=episode_seed(cfg.eval_seed, j)))
            while not env.done.all():
                a = base.act(obs, prng, greedy=True) if who == 'base' else \
                    planner.actions(env.knowledge, obs, ~env.done, rng)
                obs, _, _, _ = env.step(a)
            res[j][who] = env.capture_time.tolist()
        rec = record(cfg, res, n_batches, time.time() - t0, commit, argv)
        print(f'batch {j + 1}/{n_batches}: base {rec["base"]["mean"]:.3f}, lookahead {rec["lookahead"]["mean"]:.3f} '
              f'({rec["episodes_done"]} episodes, {time.time() - t0:.0f} s)', file=sys.stderr, flush=True)
        if cfg.out:
            os.makedirs(os.path.dirname(os.path.abspath(cfg.out)), exist_ok=True)
            with open(cfg.out + '.tmp', 'w') as f:
                json.dump(rec, f, indent=1)
            os.replace(cfg.out + '.tmp', cfg.out)
    rec = record(cfg, res, n_batches, time.time() - t0, commit, argv)
    print(json.dumps({k: v for k, v in rec.items() if k != 'capture_times'}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
