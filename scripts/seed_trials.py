"""Train one config on several seeds and tabulate the model cards against the exact optimum and
the shipped planners (all by the one evaluator, so the numbers are comparable).

    python scripts/seed_trials.py [--config FILE.yaml] --map MAP [--passable-prob P] [--num-robots N]
        [--horizon T] --seeds 0 1 2 3 4 --out results/learner_trials/NAME [--jobs 2]

Resumable: a seed whose ``<out>/s<seed>.pt`` and card exist is not trained again; if it was
trained before the config distilled (``distill_rounds`` > 0, its card without ``distill``, the same
training config otherwise), ``stage-distill`` adds that stage, as ``stage-train`` would have ended
(the policy-gradient checkpoint stays as ``s<seed>_pg.pt``). Writes
``<out>/README.md``: per seed the card's mean +- ci95 (its ``stage-eval`` command), the training
wall time and updates, and the gap to the exact optimum where the map allows one.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from typing import Optional

from topo_map.loader import add_override_args, override_flags, overrides_from_args

from stage_planner.core.resources import package_config
from stage_planner.cli.train import DEFAULT_CONFIG
from stage_planner.core.machine import describe

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WITHIN = 0.02   # "at the optimum": within 2 %


def overrides(a) -> list:
    return override_flags(overrides_from_args(a))


def config_for(a, seed: int):
    """The TrainConfig ``stage-train`` runs for this seed (the YAML, the map and its overrides, the seed)."""
    from stage_planner.learning.train_config import TrainConfig
    ov = overrides_from_args(a)
    return TrainConfig.from_dict({'map': a.map, 'passable_prob': ov.passable_prob, 'num_robots': ov.num_robots,
                                  'horizon': ov.horizon, 'seed': seed}, TrainConfig.from_yaml(a.config))


def move_files(src: str, dst: str) -> None:
    """A seed's checkpoint, card, curve and log: ``src.*`` -> ``dst.*`` (those that exist)."""
    for ext in ('.pt', '.json', '.curve.csv', '.curve.png', '.log'):
        if os.path.exists(src + ext):
            os.replace(src + ext, dst + ext)


def distill_seed(a, seed: int, pt: str) -> Optional[str]:
    """A seed trained before its recipe distilled (a card without ``distill``, the same training
    config otherwise) gets the distillation stage, as ``stage-train`` would have ended: the checkpoint
    moves to ``s<seed>_pg.*`` and ``stage-distill`` writes ``s<seed>.pt``. None when there is nothing to do."""
    card = json.load(open(pt[:-3] + '.json'))
    cfg = config_for(a, seed)
    if cfg.distill_rounds == 0 or 'distill' in card:
        return None
    if not cfg.trained_like(card.get('train_config') or {}):
        return f'seed {seed}: {os.path.relpath(pt, REPO)} was trained with another config: move it away to train it again'
    pg = pt[:-3] + '_pg'
    move_files(pt[:-3], pg)
    cmd = [sys.executable, '-m', 'stage_planner.cli.distill', '--config', a.config, '--policy', os.path.relpath(pg + '.pt', REPO),
           '--out', os.path.relpath(pt, REPO)]
    with open(pt[:-3] + '.log', 'w') as log:
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
    return f'seed {seed}: distilled {os.path.relpath(pg + ".pt", REPO)}, exit {rc}'


def train_seed(a, seed: int) -> str:
    pt = os.path.join(a.out, f's{seed}.pt')
    pg = pt[:-3] + '_pg.pt'
    if os.path.isfile(pg) and not os.path.isfile(pt[:-3] + '.json'):     # an interrupted distillation
        move_files(pg[:-3], pt[:-3])
    if os.path.isfile(pt) and os.path.isfile(pt[:-3] + '.json'):
        return distill_seed(a, seed, pt) or f'seed {seed}: done already'
    cmd = [sys.executable, '-m', 'stage_planner.cli.train', '--config', a.config, '--map', a.map, *overrides(a),
           '--seed', str(seed), '--no-progress', '--out', os.path.relpath(pt, REPO)]
    with open(pt[:-3] + '.log', 'w') as log:
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
    return f'seed {seed}: exit {rc}'


def table(a) -> str:
    rows, opt = [], None
    for seed in a.seeds:
        p = os.path.join(a.out, f's{seed}.json')
        if not os.path.isfile(p):
            continue
        c = json.load(open(p))
        ev = c['eval']
        opt = ev.get('exact_optimum') if ev.get('exact_optimum') is not None else opt
        rows.append((seed, ev, c.get('wall_time_s'), c.get('updates_run'), (c.get('distill') or {}).get('kept_round')))
    lines = [f'# Seed trials: `{os.path.relpath(a.config, REPO)}` on {a.map} {" ".join(overrides(a))}', '',
             f'Produced by `python scripts/seed_trials.py --config {os.path.relpath(a.config, REPO)} --map {a.map} '
             f'{" ".join(overrides(a))} --seeds {" ".join(map(str, a.seeds))} --out {os.path.relpath(a.out, REPO)}` '
             f'on {describe()}.', '']
    if any(os.path.isfile(os.path.join(a.out, f's{seed}_pg.pt')) for seed in a.seeds):
        lines += ['Seeds trained before the config distilled got that stage afterwards, by `stage-distill --config '
                  f'{os.path.relpath(a.config, REPO)}` on the checkpoint (kept as `s<seed>_pg.pt`, its training log '
                  '`s<seed>_pg.log`): the same policy as one `stage-train` run with the config (tests/test_distill.py).', '']
    if opt is not None:
        lines.append(f'Exact optimum (`stage-exact`): {opt:.3f}.')
        lines.append('')
    lines += ['| seed | mean capture time | ci95 | vs optimum | training wall (s) | updates | distillation round kept | reproduce |',
              '| --- | --- | --- | --- | --- | --- | --- | --- |']
    near = 0
    for seed, ev, wall, upd, kept in rows:
        gap = '' if opt is None else f'{100 * (ev["mean_capture_time"] / opt - 1):+.1f} %'
        near += opt is not None and ev['mean_capture_time'] <= opt * (1 + WITHIN)
        kept = 'not distilled' if kept is None else (f'{kept} (the trained actor)' if kept == 0 else str(kept))
        lines.append(f'| {seed} | {ev["mean_capture_time"]:.3f} | {ev["ci95"]:.3f} | {gap} | '
                     f'{wall:.0f} | {upd} | {kept} | `{ev["command"]}` |')
    if opt is not None:
        lines += ['', f'Seeds within {WITHIN:.0%} of the optimum: **{near} of {len(rows)}**.']
    return '\n'.join(lines) + '\n'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--config', default=None, help='TrainConfig YAML (default: the recommended recipe)')
    ap.add_argument('--map', required=True)
    add_override_args(ap)
    ap.add_argument('--seeds', type=int, nargs='+', required=True)
    ap.add_argument('--jobs', type=int, default=1, help='trainings at a time (each uses one torch thread)')
    ap.add_argument('--out', required=True)
    a = ap.parse_args(argv)
    a.config, a.out = os.path.abspath(a.config or package_config(DEFAULT_CONFIG)), os.path.abspath(a.out)
    os.makedirs(a.out, exist_ok=True)
    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        for msg in pool.map(lambda s: train_seed(a, s), a.seeds):
            print(msg, flush=True)
    with open(os.path.join(a.out, 'README.md'), 'w') as f:
        f.write(table(a))
    print(table(a))
    return 0


if __name__ == '__main__':
    sys.exit(main())
