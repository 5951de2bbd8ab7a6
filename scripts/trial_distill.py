#!/usr/bin/env python3
"""Learner trial: distil the rollout lookahead over a trained actor back into that actor (DAgger).

Each round, the current actor plays ``--demo-episodes`` greedy training episodes (their own seeds,
never the benchmark's list); the lookahead over the ORIGINAL checkpoint (the fixed teacher,
``stage_planner.planners.lookahead``, ``--samples`` graphs per candidate move) labels every state
they visit; the rows join the set, and ``--steps`` cross-entropy steps move the actor toward the
labels. After each round the actor is scored on a validation list (``--val-seed``, not the
benchmark's), and the best is kept (the original counts as round 0). The kept actor and the
original are then evaluated on the benchmark's list (eval seed 7, batch 50) and compared, with the
benchmark's other methods on the same episodes. With ``--out`` the state after each round is kept
in ``<out>.rounds.pt``: the same command resumes an interrupted run after its last round (the same
result as without the interruption), and the file goes once the record is written.

This measures whether one policy-improvement step survives distillation: if the distilled actor
keeps most of the lookahead's gain at the actor's speed, the recipe can end with it.

    python scripts/trial_distill.py --map museum --num-robots 2 --policy policies/museum/stage_n2_s0_pg.pt \\
        --out results/learner_trials/distill_museum_n2_s0.json
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

from stage_planner.core.machine import git_commit, invocation, limit_threads, machine_info

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))   # trial_lookahead, beside this script
from trial_lookahead import UsageError, parse_config, same_episodes  # noqa: E402


@dataclass
class DistillConfig:
    map: str = 'office'          # shipped map name or map file
    num_robots: int = 2          # team size N
    horizon: int = 30            # T, as in the benchmark
    policy: str = ''             # the trained actor (.pt with its model card): student and teacher's base
    samples: int = 16            # lookahead graphs per candidate move (16: every outcome of 4 edges)
    min_gain: float = 0.0        # the teacher leaves the base's move only for a gain above this (moves)
    rounds: int = 3              # DAgger rounds
    demo_episodes: int = 64      # greedy episodes of the current actor labelled per round
    steps: int = 200             # cross-entropy steps after each round, on all rows so far
    rows: int = 512              # rows per cross-entropy step
    lr: float = 3e-4             # actor learning rate (head and encoder) of the distillation
    anchor_kl: float = 0.0       # weight of KL(original actor || actor) on the same rows in every step (0 = none)
    val_episodes: int = 1000     # validation list (selects the round to keep)
    val_seed: int = 11           # its evaluation seed (not the benchmark's 7)
    episodes: int = 1000         # benchmark-list episodes of the final comparison
    eval_seed: int = 7           # the benchmark's evaluation seed
    eval_batch: int = 50         # the benchmark's evaluation batch
    seed: int = 0                # seeds the demonstration episodes and the row sampling
    out: str = ''                # JSON record (+ the kept actor: <out>_actor.pt with its card); default: print only


HELP = {
    'map': 'shipped map name or map file', 'num_robots': 'team size N', 'horizon': 'T, as in the benchmark',
    'policy': 'trained actor (.pt): the student and the base of the teacher', 'samples': 'lookahead graphs per move',
    'min_gain': "the teacher keeps the base's move unless another gains more than this (moves)",
    'rounds': 'DAgger rounds', 'demo_episodes': 'episodes labelled per round', 'steps': 'cross-entropy steps per round',
    'rows': 'rows per step', 'lr': 'actor learning rate',
    'anchor_kl': 'weight of KL(original || actor) on the rows of each step (0: none)', 'val_episodes': 'validation episodes',
    'val_seed': 'validation evaluation seed', 'episodes': 'benchmark-list episodes of the final comparison',
    'eval_seed': "the benchmark's evaluation seed", 'eval_batch': "the benchmark's evaluation batch",
    'seed': 'demonstration and sampling seed', 'out': 'JSON record (optional)'}


def parse(argv) -> DistillConfig:
    cfg = parse_config(DistillConfig, 'trial_distill.py', __doc__, HELP,
                       ('num_robots', 'samples', 'rounds', 'demo_episodes', 'steps', 'rows', 'val_episodes',
                        'episodes', 'eval_batch', 'horizon'), argv)
    if not cfg.policy.endswith('.pt'):
        raise UsageError('--policy must be a trained checkpoint (.pt)')
    if not cfg.lr > 0:
        raise UsageError(f'--lr must be > 0, got {cfg.lr}')
    if not cfg.anchor_kl >= 0:
        raise UsageError(f'--anchor-kl must be >= 0, got {cfg.anchor_kl}')
    if not cfg.min_gain >= 0:
        raise UsageError(f'--min-gain must be >= 0, got {cfg.min_gain}')
    return cfg


def rounds_path(cfg: DistillConfig) -> str:
    """Where the state after each round is kept (``--out`` given), so an interrupted run resumes."""
    return cfg.out + '.rounds.pt'


def save_rounds(cfg: DistillConfig, state: dict) -> None:
    if cfg.out:
        import torch
        os.makedirs(os.path.dirname(os.path.abspath(cfg.out)), exist_ok=True)
        torch.save(state, rounds_path(cfg) + '.tmp')
        os.replace(rounds_path(cfg) + '.tmp', rounds_path(cfg))


def resume_state(cfg: DistillConfig):
    """The saved state of an interrupted run with the same config (None: start afresh); a state
    saved under another config is an error, not silently replaced."""
    if not cfg.out or not os.path.exists(rounds_path(cfg)):
        return None
    import torch
    state = torch.load(rounds_path(cfg), weights_only=False)    # written by this script
    if state.get('config') != asdict(cfg):
        diff = sorted(k for k in asdict(cfg) if (state.get('config') or {}).get(k) != asdict(cfg)[k])
        raise UsageError(f'{rounds_path(cfg)} holds an interrupted run with other flags ({", ".join(diff)}): '
                         f'delete it or pass the same flags')
    return state


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        cfg = parse(argv)
        state = resume_state(cfg)
    except UsageError as e:
        print(f'trial_distill.py: error: {e}', file=sys.stderr)
        return 2
    limit_threads(1)
    from topo_map.loader import MapError, ScenarioOverrides, load_map
    from stage_planner.core.evaluate import evaluate
    from stage_planner.core.stats import mean_ci95
    from stage_planner.learning.checkpoint import CheckpointError, file_sha256, load_checkpoint, load_policy, save_policy
    from stage_planner.learning.distill import card_block, distill
    from stage_planner.learning.train_config import TrainConfig
    try:
        topo = load_map(cfg.map, ScenarioOverrides(num_robots=cfg.num_robots, horizon=cfg.horizon))
        actor, card = load_checkpoint(cfg.policy, topo)
        base = load_policy(cfg.policy, topo)
    except (MapError, CheckpointError) as e:
        print(f'trial_distill.py: error: {e}', file=sys.stderr)
        return 2
    print('trial_distill config: ' + json.dumps(asdict(cfg)), file=sys.stderr, flush=True)
    t0, commit = time.time(), git_commit()
    # the checkpoint's own training config with this trial's distillation settings
    card_tc = TrainConfig.from_card(card)
    tc = TrainConfig.from_dict({'imitation_rows': cfg.rows, 'map': cfg.map, 'num_robots': cfg.num_robots,
                                'horizon': cfg.horizon, 'distill_rounds': cfg.rounds, 'distill_samples': cfg.samples,
                                'distill_min_gain': cfg.min_gain, 'distill_demo_episodes': cfg.demo_episodes,
                                'distill_steps': cfg.steps, 'distill_lr': cfg.lr, 'distill_anchor_kl': cfg.anchor_kl,
                                'distill_val_episodes': cfg.val_episodes, 'distill_val_seed': cfg.val_seed,
                                'distill_seed': cfg.seed}, card_tc)
    if state is not None:
        print(f'trial_distill: resuming ({rounds_path(cfg)})', file=sys.stderr, flush=True)
    res = distill(tc, topo, actor, log=lambda s: print(s, file=sys.stderr, flush=True), state=state,
                  on_round=lambda st: save_rounds(cfg, {'config': asdict(cfg), **st}))
    actor.load_state_dict(res['state_dict'])
    from stage_planner.learning.learned_policy import LearnedPolicy
    from stage_planner.core.observation import MapStatic
    distilled = LearnedPolicy(actor, MapStatic.from_topo(topo), tc.structure_blind)
    final = {who: evaluate(topo, pol, cfg.episodes, cfg.eval_seed, cfg.eval_batch).capture_times.astype(float)
             for who, pol in (('base', base), ('distilled', distilled))}
    d_mean, d_half = mean_ci95(final['distilled'] - final['base'])
    rec = {'config': asdict(cfg), 'machine': machine_info(), 'git_commit': commit, 'wall_s': time.time() - t0,
           'kept_round': res['kept_round'], 'curve': res['curve'],
           **{who: dict(zip(('mean', 'ci95'), mean_ci95(ct))) for who, ct in final.items()},
           'paired_difference': {'mean': d_mean, 'ci95': d_half},
           'benchmark_methods_same_episodes': same_episodes(cfg, cfg.episodes),
           'command': invocation('trial_distill.py', argv)}
    if cfg.out:
        os.makedirs(os.path.dirname(os.path.abspath(cfg.out)), exist_ok=True)
        save_policy(os.path.splitext(cfg.out)[0] + '_actor.pt', actor, topo, tc, wall_time_s=rec['wall_s'],
                    extra={'trained_by': 'scripts/trial_distill.py', 'distilled_from': cfg.policy,
                           'kept_round': res['kept_round'], 'git_commit': commit,
                           'distill': card_block(tc, res, file_sha256(cfg.policy))})
        with open(cfg.out + '.tmp', 'w') as f:
            json.dump(rec, f, indent=1)
        os.replace(cfg.out + '.tmp', cfg.out)
        if os.path.exists(rounds_path(cfg)):
            os.remove(rounds_path(cfg))       # the record is whole: nothing to resume
    print(json.dumps({k: v for k, v in rec.items() if k != 'curve'}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
