"""Re-evaluate the benchmark's learned policies on a fresh episode list: does each reproduce its row?

    python scripts/check_fresh_seed.py [--fresh-seed 4242] [--fresh-episodes 10000] [run_benchmarks.py flags]

For every learned result of the benchmark (``<out>/benchmarks_raw``; as in its report, only policies
trained with the benchmark's training config) the committed policy is evaluated by the one
evaluator (the one ``stage-eval`` runs) on episodes drawn with ``--fresh-seed`` instead of the
benchmark's ``--eval-seed`` (same batch size): each row of benchmarks.md (the seeds together) and each
policy against its own benchmark-list mean, by the 95 % CI of the difference of the two lists' means.
Writes ``<out>/benchmarks_fresh.md`` and ``.json``; a policy already evaluated with the same seed,
episode count and checkpoint is not evaluated again.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))   # run_benchmarks, beside this script
import run_benchmarks as rb  # noqa: E402

REPO = rb.REPO


@dataclasses.dataclass
class FreshConfig:
    """Flags of this script (the benchmark's own flags select its results, as in run_benchmarks.py)."""
    fresh_seed: int = 4242         # evaluation seed of the fresh episode list (the benchmark's is 7)
    fresh_episodes: int = 10000    # episodes per policy on the fresh list
    bench: rb.BenchConfig = dataclasses.field(default_factory=rb.BenchConfig)   # the benchmark run checked


def parse_args(argv=None) -> FreshConfig:
    ap = argparse.ArgumentParser(prog='check_fresh_seed.py', description=__doc__.split('\n')[0])
    ap.add_argument('--fresh-seed', type=int, default=FreshConfig.fresh_seed,
                    help='evaluation seed of the fresh list (not the benchmark\'s --eval-seed)')
    ap.add_argument('--fresh-episodes', type=int, default=FreshConfig.fresh_episodes, help='episodes per policy')
    ap.error = lambda msg: (_ for _ in ()).throw(rb.UsageError(msg))
    a, rest = ap.parse_known_args(argv)
    bench, _ = rb.parse_args(rest)      # --out, --policies, --train-config, --smoke ... as the benchmark took them
    cfg = FreshConfig(fresh_seed=a.fresh_seed, fresh_episodes=a.fresh_episodes, bench=bench)
    if cfg.fresh_episodes < 1:
        raise rb.UsageError(f'--fresh-episodes must be >= 1, got {cfg.fresh_episodes}')
    if cfg.fresh_seed == bench.eval_seed:
        raise rb.UsageError(f'--fresh-seed {cfg.fresh_seed} is the benchmark\'s own evaluation seed: pick another')
    if not os.path.isdir(os.path.join(bench.out, 'benchmarks_raw')):
        raise rb.UsageError(f'no benchmark results in {os.path.join(bench.out, "benchmarks_raw")} (--out)')
    return cfg


REFERENCE = 'optimistic'   # a planner evaluated on the fresh list too: did the list move, or the policy?


def fresh_eval(cfg: FreshConfig, row: dict, done: dict, method: str = '') -> dict:
    """The fresh-list evaluation of a learned result row's policy, or (``method``) of that planner
    on the row's map and team; reused from ``done`` when seed, episodes and checkpoint are the same."""
    from stage_planner.core.evaluate import eval_record, evaluate
    from stage_planner.learning.checkpoint import file_sha256
    seed, episodes, batch = cfg.fresh_seed, cfg.fresh_episodes, cfg.bench.eval_batch
    key = fresh_key(row, method)
    want = {'seed': seed, 'episodes': episodes, 'batch': batch,
            'sha': None if method else file_sha256(os.path.join(REPO, row['policy']))[:16]}
    if key in done and all(done[key].get(k) == v for k, v in want.items()) and 'capture_times' in done[key]:
        return done[key]
    topo = rb.topo_for(row['map_arg'], row['team_size'], row['horizon'])
    if method:
        from stage_planner.planners.baselines import BASELINES
        policy, who = BASELINES[method](), ['--baseline', method]
    else:
        from stage_planner.learning.checkpoint import load_policy
        policy, who = load_policy(os.path.join(REPO, row['policy']), topo), ['--policy', row['policy']]
    t0 = time.time()
    res = evaluate(topo, policy, episodes, seed, batch)
    return {**want, **eval_record(res, rb.row_map_args(row), who, seed, batch), 'eval_s': time.time() - t0,
            'capture_times': res.capture_times.tolist()}


def fresh_key(row: dict, method: str = '') -> str:
    return f'{method}:{row["map"]}:n{row["team_size"]}' if method else row['policy']


def report(cfg: FreshConfig, rows: list, planners: dict, fresh: dict, command: str) -> str:
    """``rows``: the learned results; ``planners``: the benchmark's REFERENCE row per (map, N)."""
    from stage_planner.core.machine import describe
    from stage_planner.core.stats import mean_ci95, runs_ci95
    pooled = {(r['map'], r['team_size'], r['method']): r for r in rb.aggregate(rows)}
    groups: dict = {}
    for r in sorted(rows, key=lambda r: (r['map'], r['team_size'], r['method'], r['seed'])):
        groups.setdefault((r['map'], r['team_size'], r['method']), []).append(r)
    lines = ['# Benchmark policies on a fresh episode list', '',
             f'Command: `{command}`; machine: {describe()}, torch 1 thread. Every learned policy of '
             f'[benchmarks.md](benchmarks.md) (the committed checkpoint, sha256 prefix in the JSON) on '
             f'{cfg.fresh_episodes} episodes drawn with seed {cfg.fresh_seed} (the benchmark: seed '
             f'{cfg.bench.eval_seed}, {rows[0]["episodes"]} episodes), by the same evaluator. Both lists are '
             'samples of the same episode distribution, so a policy reproduces a number when the difference '
             'between its two means lies inside the 95 % CI of that difference (sqrt(ci_1^2 + ci_2^2), the '
             'lists being independent). The same checkpoints run on both lists, so these CIs have the '
             'episode term only (no spread between training seeds, `runs_ci95(seed_term=False)`).', '',
             '## Rows: the seeds of a benchmark row together', '',
             '"row" is the benchmarks.md entry (its CI adds the spread between the seeds); "same policies" '
             'is that mean with the episode-only CI.', '',
             '| map | N | method | seeds | row | same policies, benchmark list | same policies, fresh list '
             '| fresh - benchmark | reproduced | fresh mean inside the row\'s CI |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    n_rep = n_in = 0
    for key, rs in groups.items():
        p = pooled[key]
        b_mean, b_ci = runs_ci95([r['capture_times'] for r in rs], seed_term=False)
        f_mean, f_ci = runs_ci95([fresh[fresh_key(r)]['capture_times'] for r in rs], seed_term=False)
        d, d_ci = f_mean - b_mean, float(np.hypot(b_ci, f_ci))
        rep, inside = abs(d) <= d_ci, abs(f_mean - p['mean_capture_time']) <= p['ci95']
        n_rep, n_in = n_rep + rep, n_in + inside
        lines.append(f'| {key[0]} | {key[1]} | {key[2]} | {len(rs)} | {p["mean_capture_time"]:.2f} +- {p["ci95"]:.2f} '
                     f'| {b_mean:.2f} +- {b_ci:.2f} | {f_mean:.2f} +- {f_ci:.2f} | {d:+.2f} +- {d_ci:.2f} '
                     f'| {"yes" if rep else "**no**"} | {"yes" if inside else "no"} |')
    lines += ['', f'{n_rep} of {len(groups)} rows reproduced (difference inside its CI); {n_in} of {len(groups)} '
              'fresh means inside the row\'s own CI.', '',
              '## Each policy', '',
              f'The {REFERENCE} planner is run on the fresh list too: "- {REFERENCE}" is the policy\'s mean minus '
              f'the planner\'s on each list, which stays put if only the list got harder or easier.', '',
              f'| map | N | method | seed | benchmark list | fresh list | fresh - benchmark | reproduced '
              f'| - {REFERENCE}: benchmark list | - {REFERENCE}: fresh list |',
              '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    n_pol = 0
    for key, rs in groups.items():
        for r in rs:
            f = fresh[fresh_key(r)]
            _, ci_own = mean_ci95(np.asarray(r['capture_times'], float))
            d, d_ci = f['mean_capture_time'] - r['mean_capture_time'], float(np.hypot(ci_own, f['ci95']))
            n_pol += abs(d) <= d_ci
            ref, ref_f = planners.get(key[:2]), fresh.get(fresh_key(r, REFERENCE))
            d_bench = f'{r["mean_capture_time"] - ref["mean_capture_time"]:+.2f}' if ref else 'not run'
            d_fresh = f'{f["mean_capture_time"] - ref_f["mean_capture_time"]:+.2f}' if ref_f else 'not run'
            lines.append(f'| {r["map"]} | {r["team_size"]} | {r["method"]} | {r["seed"]} | '
                         f'{r["mean_capture_time"]:.2f} +- {ci_own:.2f} | {f["mean_capture_time"]:.2f} +- {f["ci95"]:.2f} | '
                         f'{d:+.2f} +- {d_ci:.2f} | {"yes" if abs(d) <= d_ci else "**no**"} | {d_bench} | {d_fresh} |')
    lines += ['', f'{n_pol} of {len(rows)} policies reproduce their own benchmark-list mean. Each fresh number is '
              'reproduced by the `command` stored with it in benchmarks_fresh.json.', '']
    return '\n'.join(lines)


def main(argv=None) -> int:
    try:
        cfg = parse_args(argv)
    except rb.UsageError as e:
        print(f'check_fresh_seed.py: error: {e}', file=sys.stderr)
        return 2
    from stage_planner.core.machine import invocation, limit_threads
    from stage_planner.learning.checkpoint import CheckpointError
    limit_threads(1)
    print('check_fresh_seed config: ' + json.dumps(dataclasses.asdict(cfg)), file=sys.stderr)
    command = invocation('check_fresh_seed.py', argv)
    try:
        raw = rb.load_raw(cfg.bench)
    except CheckpointError as e:
        print(f'check_fresh_seed.py: error: {e}', file=sys.stderr)
        return 2
    rows = [r for r in raw if r['method'] in rb.LEARNED]
    planners = {(r['map'], r['team_size']): r for r in raw if r['method'] == REFERENCE}
    if not rows:
        print(f'check_fresh_seed.py: error: no learned results in {cfg.bench.out}/benchmarks_raw', file=sys.stderr)
        return 1
    jp = os.path.join(cfg.bench.out, 'benchmarks_fresh.json')
    done = json.load(open(jp)) if os.path.isfile(jp) else {}
    firsts = {(r['map'], r['team_size']): r for r in rows}     # one planner run per (map, N)
    for r, method in [(r, '') for r in rows] + [(r, REFERENCE) for r in firsts.values()]:
        key = fresh_key(r, method)
        done[key] = fresh_eval(cfg, r, done, method)
        print(f'  {key}: {done[key]["mean_capture_time"]:.3f}', file=sys.stderr, flush=True)
        with open(jp + '.tmp', 'w') as f:      # after every evaluation: an interrupted run resumes
            json.dump(done, f, indent=1)
        os.replace(jp + '.tmp', jp)
    with open(os.path.join(cfg.bench.out, 'benchmarks_fresh.md'), 'w') as f:
        f.write(report(cfg, rows, planners, done, command))
    print(f'check_fresh_seed: wrote {os.path.join(cfg.bench.out, "benchmarks_fresh.md")}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
