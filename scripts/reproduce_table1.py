#!/usr/bin/env python3
"""Reproduce STAGE Table I (ablations on simple_case at p = 0.3 / 0.5 / 0.7) on this machine.

For every variant (STAGE, no_bi_scale, no_long_range, no_counterfactual, no_entropy) x p x seed it
trains with the library trainer from ``config/train_simple_case.yaml`` (reduced budget: see
``--updates`` / ``--seeds``), evaluates the greedy policy over ``--episodes`` episodes with
``stage_planner.core.evaluate.evaluate`` and writes ``results/table1.md`` + ``results/table1.csv`` with the
paper's numbers and the exact optimum (``stage_planner.planners.exact``) beside ours. Per-run results are
cached as JSON under ``--work`` so an interrupted run resumes; the table is rewritten after every run.

    nice python scripts/reproduce_table1.py --seeds 1 --updates 200 --episodes 2000
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(REPO, 'ros2_ws', 'src', 'stage_planner', 'config', 'train_simple_case.yaml')
PAPER = {  # Table I of the paper (mean capture time; 10 training runs x 1,000 searches each)
    'none': (5.481, 4.982, 4.529),
    'no_bi_scale': (5.756, 5.475, 5.244),
    'no_long_range': (5.769, 5.401, 5.205),
    'no_counterfactual': (5.701, 5.962, 6.191),
    'no_entropy': (5.510, 5.456, 5.092),
}
LABEL = {'none': 'STAGE', 'no_bi_scale': 'No Bi-Scale GAT Encoder', 'no_long_range': 'No Long-Range GAT',
         'no_counterfactual': 'No Counterfactual Marginalization', 'no_entropy': 'No Entropy Regularization'}
PS = (0.3, 0.5, 0.7)


def run_one(variant: str, p: float, seed: int, args) -> dict:
    import torch
    from topo_map.loader import ScenarioOverrides, load_map
    from stage_planner.core.evaluate import evaluate
    from stage_planner.learning.train import train
    from stage_planner.learning.train_config import TrainConfig
    tc = TrainConfig.from_yaml(args.config)
    over = {'passable_prob': p, 'seed': seed, 'ablation': variant, 'threads': 1, 'workers': args.workers}
    if args.updates:
        over['updates'] = args.updates
    if args.max_minutes:
        over['max_minutes'] = args.max_minutes
    if args.train_eval_episodes:
        over['eval_episodes'] = args.train_eval_episodes
    tc = TrainConfig.from_dict(over, tc)
    tc = (tc.apply_ablation() if variant != 'none' else tc).validate()
    topo = load_map('simple_case', ScenarioOverrides(passable_prob=p))
    torch.manual_seed(seed)
    res = train(tc, topo, progress=False, log=lambda s: None)
    ev = evaluate(topo, res['trainer'].policy(), episodes=args.episodes, seed=50_000 + seed, batch=1000)
    return {'variant': variant, 'p': p, 'seed': seed, 'mean_capture_time': ev.mean_capture_time,
            'ci95': ev.ci95, 'episodes': ev.episodes, 'updates_run': res['updates_run'],
            'episodes_trained': res['trainer'].episodes_done, 'train_wall_s': res['wall_time'],
            'command': ' '.join(['python'] + sys.argv), 'machine': _machine(args)}


def _machine(args, detail: bool = False) -> str:
    """This machine and ``--machine-note``; ``detail``: with the platform and threads (the table's line)."""
    from stage_planner.core import machine
    return (f'{os.cpu_count()} CPUs, {machine.cpu_model()}'
            + (f', {platform.platform()}; torch threads 1 per run' if detail else '')
            + (f'; {args.machine_note}' if args.machine_note else ''))


def exact_optima() -> dict:
    from topo_map.loader import ScenarioOverrides, load_map
    from stage_planner.planners.exact import ExactPlanner
    return {p: ExactPlanner(load_map('simple_case', ScenarioOverrides(passable_prob=p))).optimal_mean_capture_time()
            for p in PS}


def all_runs(work: str) -> list:
    """Every cached run in ``work`` (several invocations may share it, e.g. one per variant subset)."""
    out = []
    for name in sorted(os.listdir(work)):
        if name.endswith('.json'):
            with open(os.path.join(work, name)) as f:
                out.append(json.load(f))
    return out


def _machine_line(md: str, default: str) -> str:
    """The 'Machine:' line of an existing table: a re-render that trained nothing (every run cached)
    keeps the machine the runs were trained on."""
    with open(md, encoding='utf-8') as f:
        return next((line.rstrip('\n') for line in f if line.startswith('Machine: ')), default)


def _machines_of_runs(runs: list) -> list:
    """A line naming the machine of each run, when the runs record it and there is more than one."""
    from collections import Counter
    seen = Counter(r.get('machine', 'not recorded (trained before runs recorded their machine)') for r in runs)
    if len(seen) < 2:
        return []
    return ['Runs by machine: ' + '; '.join(f'{m}: {k}' for m, k in sorted(seen.items())) + '.', '']


def _capped_runs(runs: list, args) -> list:
    """A line counting the runs that the config's wall-clock cap (``max_minutes``) stopped before its
    ``updates``: the cap binds on a loaded or slower machine, so those seeds trained less."""
    from stage_planner.learning.train_config import TrainConfig
    cfg = TrainConfig.from_yaml(args.config)
    updates, minutes = args.updates or cfg.updates, args.max_minutes or cfg.max_minutes
    short = [r for r in runs if r['updates_run'] < updates]
    if not short:
        return []
    by = {}
    for r in short:
        by.setdefault(LABEL[r['variant']], []).append(r)
    return [f'{len(short)} of the {len(runs)} runs stopped at the wall-clock cap ({minutes:g} min) before '
            f'{updates} updates (' + '; '.join(f'{v}: {len(rs)}, {min(r["updates_run"] for r in rs)}-'
                                               f'{max(r["updates_run"] for r in rs)} updates'
                                               for v, rs in by.items())
            + '): the cap binds when the machine is loaded or slower, so those seeds trained less.', '']


def write_table(runs: list, opt: dict, args, wall: float) -> None:
    import numpy as np
    runs = all_runs(args.work)
    agg = {}
    for r in runs:
        agg.setdefault((r['variant'], r['p']), []).append(r)
    counts = sorted({len(v) for v in agg.values()}) or [0]
    nseeds = str(counts[0]) if len(counts) == 1 else f'{counts[0]}-{counts[-1]}'   # a sweep still running
    os.makedirs(os.path.dirname(args.md), exist_ok=True)
    with open(args.csv, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['variant', 'p', 'ours_mean', 'ours_sd_over_seeds', 'seeds', 'eval_episodes_per_seed',
                    'paper', 'exact_optimum', 'mean_train_wall_s'])
        for v in PAPER:
            for j, p in enumerate(PS):
                rs = agg.get((v, p), [])
                ms = [r['mean_capture_time'] for r in rs]
                w.writerow([v, p, f'{np.mean(ms):.3f}' if ms else '', f'{np.std(ms):.3f}' if len(ms) > 1 else '',
                            len(ms), args.episodes, PAPER[v][j], f'{opt[p]:.3f}',
                            f'{np.mean([r["train_wall_s"] for r in rs]):.0f}' if rs else ''])
    here = f'Machine: {_machine(args, detail=True)}.'
    lines = [f'# {args.title} (mean capture time, lower is better)', '',
             here if wall > 0 or not os.path.isfile(args.md) else _machine_line(args.md, here), '',
             *_machines_of_runs(runs),
             'Command(s): ' + ', '.join(f'`{c}`' for c in sorted({r.get('command', '') for r in runs} or {''})), '',
             f'Protocol (ours, reduced): {nseeds} training seed(s) per cell, training config '
             f'`{os.path.relpath(args.config, REPO)}`' + (f' with updates={args.updates}' if args.updates else '')
             + (f', max_minutes={args.max_minutes}' if args.max_minutes else '')
             + (f', eval_episodes={args.train_eval_episodes}' if args.train_eval_episodes else '')
             + (f', workers={args.workers} (data-parallel)' if getattr(args, 'workers', 1) > 1 else '')
             + f'; each trained greedy policy evaluated over {args.episodes} episodes (uncaptured counts T = 20). '
             'Paper: 10 training runs x 1,000 searches. Exact optimum: `stage_planner.planners.exact` (full-information DP over team knowledge).',
             '', f'Training runs in the table: {len(runs)}; sum of their training wall times '
             f'{sum(r["train_wall_s"] for r in runs) / 60:.1f} min ('
             + (f'this invocation: {wall / 60:.1f} min' if wall > 0 else 're-rendered from the cached runs, nothing trained')
             + ').', '',
             *_capped_runs(runs, args),
             '| Variant | p = 0.3 ours | paper | p = 0.5 ours | paper | p = 0.7 ours | paper |',
             '|---|---|---|---|---|---|---|']
    for v in PAPER:
        cells = []
        for j, p in enumerate(PS):
            ms = [r['mean_capture_time'] for r in agg.get((v, p), [])]
            ours = (f'{np.mean(ms):.3f}' + (f' ± {np.std(ms):.3f}' if len(ms) > 1 else '')) if ms else 'not run'
            cells += [ours, f'{PAPER[v][j]:.3f}']
        lines.append(f'| {LABEL[v]} | ' + ' | '.join(cells) + ' |')
    cards = []
    for p in PS:
        cp = os.path.join(REPO, 'policies', 'simple_case', f'p{int(round(p * 10)):02d}.json')
        try:
            with open(cp) as f:
                cards.append(json.load(f)['eval'])
        except (OSError, ValueError, KeyError):
            cards.append(None)
    if any(cards):
        lines.append('| STAGE, full budget (committed policies/simple_case/pXX.pt, 10,000 episodes) | '
                     + ' | '.join((f'{c["mean_capture_time"]:.3f}' if c else 'n/a') + f' | {PAPER["none"][j]:.3f}'
                                  for j, c in enumerate(cards)) + ' |')
    lines.append('| Exact optimum | ' + ' | '.join(f'{opt[p]:.3f} | –' for p in PS) + ' |')
    lines += ['', '± = standard deviation over training seeds (when more than one).', '',
              'Training seeds whose policy is within 2 % of the exact optimum (the learning-core target):', '',
              '| Variant | p = 0.3 | p = 0.5 | p = 0.7 |', '|---|---|---|---|']
    for v in PAPER:
        cells = []
        for p in PS:
            ms = [r['mean_capture_time'] for r in agg.get((v, p), [])]
            cells.append(f'{sum(m <= 1.02 * opt[p] for m in ms)} of {len(ms)}' if ms else 'not run')
        lines.append(f'| {LABEL[v]} | ' + ' | '.join(cells) + ' |')
    lines += ['', f'{nseeds} training seed(s) per cell, NOT the paper protocol (10 training runs x 1,000 '
              'searches); each run\'s 95 % CI over its evaluation episodes is in the per-run list below. '
              'Interpretation: [README.md](README.md) in this folder, "Where the learner stands" and "Reading Table I".', '',
              'Per run (variant, p, seed: mean capture time, updates, training wall s):', '']
    for r in sorted(runs, key=lambda r: (list(PAPER).index(r['variant']), r['p'], r['seed'])):
        lines.append(f'- {r["variant"]}, p={r["p"]}, seed {r["seed"]}: {r["mean_capture_time"]:.3f} '
                     f'(± {r["ci95"]:.3f} ci95, {r["episodes"]} ep), {r["updates_run"]} updates, '
                     f'{r["train_wall_s"]:.0f} s')
    with open(args.md, 'w') as f:
        f.write('\n'.join(lines) + '\n')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', type=int, default=1)
    ap.add_argument('--updates', type=int, default=None, help='override TrainConfig.updates')
    ap.add_argument('--max-minutes', type=float, default=None, help='override TrainConfig.max_minutes')
    ap.add_argument('--episodes', type=int, default=2000, help='evaluation episodes per trained policy')
    ap.add_argument('--train-eval-episodes', type=int, default=None,
                    help='override TrainConfig.eval_episodes (periodic greedy checks during training)')
    ap.add_argument('--variants', default=','.join(PAPER))
    ap.add_argument('--config', default=CONFIG, help='TrainConfig YAML every run starts from')
    ap.add_argument('--ps', default=','.join(map(str, PS)),
                    help='comma-separated subset of the passability priors 0.3,0.5,0.7 (split a run over processes)')
    ap.add_argument('--workers', type=int, default=1,
                    help='training processes per run (TrainConfig.workers; data-parallel, 1 thread each)')
    ap.add_argument('--title', default='Table I reproduction: STAGE ablations on simple_case',
                    help='heading of the markdown table')
    ap.add_argument('--machine-note', default='', help='what else ran on the machine (written beside its name)')
    ap.add_argument('--work', default=os.path.join(REPO, 'results', 'table1_runs'))
    ap.add_argument('--md', default=os.path.join(REPO, 'results', 'table1.md'))
    ap.add_argument('--csv', default=os.path.join(REPO, 'results', 'table1.csv'))
    args = ap.parse_args(argv)
    variants = [v for v in args.variants.split(',') if v]
    bad = [v for v in variants if v not in PAPER]
    if bad:
        print(f'reproduce_table1: unknown variant(s) {", ".join(bad)} (choose from {", ".join(PAPER)})', file=sys.stderr)
        return 2
    try:
        ps = [float(x) for x in args.ps.split(',') if x]
    except ValueError:
        ps = None
    if not ps or any(p not in PS for p in ps):
        print(f'reproduce_table1: --ps {args.ps!r}: choose a comma-separated subset of {",".join(map(str, PS))}',
              file=sys.stderr)
        return 2
    if args.workers < 1:
        print(f'reproduce_table1: --workers must be >= 1, got {args.workers}', file=sys.stderr)
        return 2
    os.makedirs(args.work, exist_ok=True)
    opt = exact_optima()
    t0 = time.time()
    runs, trained = [], 0
    for seed in range(args.seeds):
        for p in ps:
            for v in variants:
                path = os.path.join(args.work, f'{v}_p{int(round(p * 10)):02d}_s{seed}.json')
                if os.path.isfile(path):
                    with open(path) as f:
                        runs.append(json.load(f))
                    continue
                r = run_one(v, p, seed, args)
                with open(path, 'w') as f:
                    json.dump(r, f, indent=1)
                runs.append(r)
                trained += 1
                print(f'{v} p={p} seed {seed}: {r["mean_capture_time"]:.3f} ({r["train_wall_s"]:.0f} s)', flush=True)
                write_table(runs, opt, args, time.time() - t0)
    write_table(runs, opt, args, time.time() - t0 if trained else 0.0)
    return 0


if __name__ == '__main__':
    sys.exit(main())
