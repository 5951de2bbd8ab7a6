"""Where STAGE gains and loses against the MILP: the benchmark's episodes split by the target's start.

    python scripts/benchmark_breakdown.py [run_benchmarks.py flags, e.g. --out results]

Reads the benchmark's raw results (``<out>/benchmarks_raw``; as in its report, only learned
policies trained with its training config) and regenerates what each episode of the shared list
starts from (:func:`stage_planner.core.evaluate.episode_list`: the same resets the evaluator ran).
For every (map, N) with STAGE and MILP results: per target start node, the episodes, each method's
mean capture time (STAGE: the mean over its seeds per episode) and the paired STAGE - MILP
difference with its 95 % CI over those episodes; then the share of episodes each method ends at T
(uncaptured, or caught on the last move). Writes ``<out>/benchmark_breakdown.md``. No policy is run: seconds.
"""
from __future__ import annotations

import os
import sys
from typing import Dict, List

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))   # run_benchmarks, beside this script
import run_benchmarks as rb  # noqa: E402

METHODS = ('stage', 'milp', 'optimistic')


def per_episode(rows: List[dict]) -> Dict[tuple, Dict[str, np.ndarray]]:
    """``{(map, N): {method: [S, K] capture times}}``: the first K episodes every method of that
    configuration ran, one row per seed (S = 1 for a planner)."""
    out: Dict[tuple, Dict[str, list]] = {}
    for r in rows:
        if r['method'] in METHODS:
            out.setdefault((r['map'], r['team_size']), {}).setdefault(r['method'], []).append(r)
    cells = {}
    for key, by in out.items():
        if not {'stage', 'milp'} <= set(by):
            continue
        K = min(len(r['capture_times']) for rs in by.values() for r in rs)
        cells[key] = {m: np.asarray([r['capture_times'][:K] for r in rs], float) for m, rs in by.items()}
    return cells


def breakdown(topo, runs: Dict[str, np.ndarray], seed: int, batch: int, horizon: int) -> List[str]:
    """The markdown table of one configuration (``runs`` from :func:`per_episode`)."""
    from stage_planner.core.evaluate import episode_list
    from stage_planner.core.stats import mean_ci95
    times = {m: r.mean(axis=0) for m, r in runs.items()}       # [K]: the seeds' mean per episode
    K = len(times['stage'])
    start, _ = episode_list(topo, K, seed, batch)
    present = [m for m in METHODS if m in times]
    L = ['| target start node | episodes | ' + ' | '.join(rb.LABEL[m] for m in present) + ' | STAGE - MILP |',
         '|---|---|' + '---|' * len(present) + '---|']
    for v in np.unique(start):
        sel = start == v
        d, h = mean_ci95(times['stage'][sel] - times['milp'][sel]) if sel.sum() > 1 else (
            float(times['stage'][sel][0] - times['milp'][sel][0]), float('nan'))
        L.append(f'| {topo.node_ids[v]} | {int(sel.sum())} | '
                 + ' | '.join(f'{times[m][sel].mean():.2f}' for m in present) + f' | {d:+.2f} +- {h:.2f} |')
    d, h = mean_ci95(times['stage'] - times['milp'])
    L.append(f'| all | {K} | ' + ' | '.join(f'{times[m].mean():.2f}' for m in present) + f' | {d:+.2f} +- {h:.2f} |')
    L += ['', 'Episodes ending at T = %d (uncaptured, or caught on the last move; STAGE: the mean share over '
          'its seeds): ' % horizon + ', '.join(f'{rb.LABEL[m]} {np.mean(runs[m] >= horizon):.3f}' for m in present)
          + f'; ended at T by every STAGE seed: {np.mean((runs["stage"] >= horizon).all(axis=0)):.3f}', '']
    return L


def main(argv=None) -> int:
    try:
        cfg, _ = rb.parse_args(argv)
    except rb.UsageError as e:
        print(f'benchmark_breakdown.py: error: {e}', file=sys.stderr)
        return 2
    raw = os.path.join(cfg.out, 'benchmarks_raw')
    if not os.path.isdir(raw):
        print(f'benchmark_breakdown.py: error: no benchmark results in {raw} (--out)', file=sys.stderr)
        return 2
    rows = rb.load_raw(cfg)
    cells = per_episode(rows)
    if not cells:
        print(f'benchmark_breakdown.py: error: no configuration in {raw} has both STAGE and MILP results',
              file=sys.stderr)
        return 2
    from stage_planner.core.machine import invocation
    command = invocation('benchmark_breakdown.py', argv)
    L = ['# Benchmark breakdown: STAGE against the MILP by the target\'s start', '',
         f'Written by `{command}` from `{os.path.relpath(raw, rb.REPO)}` (the rows of benchmarks.md; no '
         'policy is run). Each episode\'s target start is regenerated from the shared list (the eval '
         'seed and batch its rows record). Mean capture time in moves, uncaptured = T; '
         'STAGE - MILP is paired on the same episodes, +- its 95 % CI over those episodes '
         '(the seeds averaged per episode first).', '']
    for (m, N) in sorted(cells, key=lambda k: (rb.FULL['maps'].index(k[0]) if k[0] in rb.FULL['maps'] else 9, k)):
        row = next(r for r in rows if r['map'] == m and r['team_size'] == N and r['method'] == 'milp')
        topo = rb.topo_for(row.get('map_arg', m), N, row['horizon'])
        L += [f'## {m}, N = {N}', ''] + breakdown(topo, cells[(m, N)], row['eval_seed'], row['eval_batch'], row['horizon'])
    path = os.path.join(cfg.out, 'benchmark_breakdown.md')
    with open(path, 'w') as f:
        f.write('\n'.join(L))
    print(f'benchmark_breakdown.py: wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
