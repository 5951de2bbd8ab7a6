"""Re-evaluate the benchmark's learned policies on a fresh episode list: does each reproduce its row?

    python scripts/check_fresh_seed.py [--fresh-seed 4242] [--fresh-episodes 10000] [run_benchmarks.py flags]

For every learned result of the benchmark (``<out>/benchmarks_raw``; as in its report, only policies
trained with the benchmark's training config) the committed policy is evaluated by the one
evaluator (the one ``stage-eval`` runs) on episodes drawn with ``--fresh-seed`` instead of the
benchmark's ``--eval-seed`` (same batch size), and compared with its row of benchmarks.md
(episodes pooled over training seeds, 95 % CI).
Writes ``<out>/benchmarks_fresh.md`` and ``.json``; a policy already evaluated with the same seed,
episode count and checkpoint is not evaluated again.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import shlex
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
    ap = argparse.ArgumentParser(prog='check_fresh_seed.py', description=__doc__.split('\n')[0], add_help=True)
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


def _sha(path: str) -> str:
    with open(path, 'rb') as f:
        return hashlib.sha256(f.read()).hexdigest()[:16]


def fresh_eval(cfg: FreshConfig, row: dict, done: dict) -> dict:
    """The fresh-list evaluation of one learned result row's policy (reused from ``done`` when the
    seed, episode count and checkpoint are the same)."""
    from stage_planner.core.evaluate import evaluate
    from stage_planner.learning.checkpoint import load_policy
    path = os.path.join(REPO, row['policy'])
    key = row['policy']
    seed, episodes, batch = cfg.fresh_seed, cfg.fresh_episodes, cfg.bench.eval_batch
    want = {'seed': seed, 'episodes': episodes, 'batch': batch, 'sha': _sha(path)}
    if key in done and all(done[key].get(k) == v for k, v in want.items()):
        return done[key]
    topo = rb.topo_for(row['map_arg'], row['team_size'], row['horizon'])
    t0 = time.time()
    res = evaluate(topo, load_policy(path, topo), episodes, seed, batch)
    cmd = (f'stage-eval --map {row["map_arg"]} --num-robots {row["team_size"]} --horizon {row["horizon"]} '
           f'--policy {shlex.quote(row["policy"])} --episodes {episodes} --seed {seed} --batch {batch}')
    return {**want, 'mean_capture_time': res.mean_capture_time, 'ci95': res.ci95, 'command': cmd,
            'eval_s': time.time() - t0}


def report(cfg: FreshConfig, rows: list, fresh: dict, command: str) -> str:
    from stage_planner.core.machine import describe
    from stage_planner.core.stats import mean_ci95
    pooled = {(r['map'], r['team_size'], r['method']): r for r in rb.aggregate(rows)}
    lines = ['# Benchmark policies on a fresh episode list', '',
             f'Command: `{command}`; machine: {describe()}, torch 1 thread. Every learned policy of '
             f'[benchmarks.md](benchmarks.md) (the committed checkpoint, sha256 prefix in the JSON) on '
             f'{cfg.fresh_episodes} episodes drawn with seed {cfg.fresh_seed} (the benchmark: seed '
             f'{cfg.bench.eval_seed}), by the same evaluator; "row" is its benchmarks.md entry (episodes '
             f'pooled over training seeds, 95 % CI). Inside: the fresh mean lies in the row\'s CI.', '',
             '| map | N | method | seed | policy | benchmark list (this policy) | row | fresh list | inside the row\'s CI |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    inside = 0
    for r in sorted(rows, key=lambda r: (r['map'], r['team_size'], r['method'], r['seed'])):
        f, p = fresh[r['policy']], pooled[(r['map'], r['team_size'], r['method'])]
        ok = abs(f['mean_capture_time'] - p['mean_capture_time']) <= p['ci95']
        inside += ok
        _, ci_own = mean_ci95(np.asarray(r['capture_times'], float))
        lines.append(f'| {r["map"]} | {r["team_size"]} | {r["method"]} | {r["seed"]} | `{r["policy"]}` | '
                     f'{r["mean_capture_time"]:.2f} +- {ci_own:.2f} | {p["mean_capture_time"]:.2f} +- {p["ci95"]:.2f} '
                     f'({p["seeds"]} seed(s)) | {f["mean_capture_time"]:.2f} +- {f["ci95"]:.2f} | '
                     f'{"yes" if ok else "**no**"} |')
    lines += ['', f'{inside} of {len(rows)} policies inside their row\'s CI. Each fresh number is reproduced by '
              'the `command` stored with it in benchmarks_fresh.json.', '']
    return '\n'.join(lines)


def main(argv=None) -> int:
    try:
        cfg = parse_args(argv)
    except rb.UsageError as e:
        print(f'check_fresh_seed.py: error: {e}', file=sys.stderr)
        return 2
    from stage_planner.core.machine import limit_threads
    from stage_planner.learning.checkpoint import CheckpointError
    limit_threads(1)
    command = 'python scripts/check_fresh_seed.py ' + ' '.join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    try:
        rows = [r for r in rb.load_raw(cfg.bench) if r['method'] in rb.LEARNED]
    except CheckpointError as e:
        print(f'check_fresh_seed.py: error: {e}', file=sys.stderr)
        return 2
    if not rows:
        print(f'check_fresh_seed.py: error: no learned results in {cfg.bench.out}/benchmarks_raw', file=sys.stderr)
        return 1
    jp = os.path.join(cfg.bench.out, 'benchmarks_fresh.json')
    done = json.load(open(jp)) if os.path.isfile(jp) else {}
    for r in rows:
        done[r['policy']] = fresh_eval(cfg, r, done)
        print(f'  {r["policy"]}: {done[r["policy"]]["mean_capture_time"]:.3f}', file=sys.stderr, flush=True)
        with open(jp + '.tmp', 'w') as f:      # after every policy: an interrupted run resumes
            json.dump(done, f, indent=1)
        os.replace(jp + '.tmp', jp)
    with open(os.path.join(cfg.bench.out, 'benchmarks_fresh.md'), 'w') as f:
        f.write(report(cfg, rows, done, command))
    print(f'check_fresh_seed: wrote {os.path.join(cfg.bench.out, "benchmarks_fresh.md")}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
