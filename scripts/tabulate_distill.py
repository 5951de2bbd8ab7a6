#!/usr/bin/env python3
"""Tabulate ``trial_distill.py`` records: per configuration and seed, the validation score of each
round, the round kept, the benchmark-list means before and after, the paired difference, the wall
time and the command's machine; per configuration the seeds' average against the MILP and the
optimistic planner on the same list (from the records' ``benchmark_methods_same_episodes``).

    python scripts/tabulate_distill.py results/learner_trials/distill_*_g005_kl1*.json \\
        --out results/learner_trials/distill_recipe.md
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections import defaultdict

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SEED = re.compile(r'stage_n\d+_s(\d+)(?:_pg)?\.pt$')


def load(paths):
    """``{(map, N): {seed: record}}``; of two records of one seed the later file name wins (a re-run)."""
    out = defaultdict(dict)
    for p in sorted(paths):
        if p.endswith('_actor.json'):          # the kept actor's model card beside a record
            continue
        with open(p) as f:
            rec = json.load(f)
        c = rec['config']
        m = SEED.search(c['policy'])
        if m is None:
            continue
        out[(c['map'], c['num_robots'])][int(m.group(1))] = dict(rec, path=p)
    return out


def planner_mean(rec: dict, method: str):
    for k, v in (rec.get('benchmark_methods_same_episodes') or {}).items():
        if k.startswith(method):
            return v['mean'] if isinstance(v, dict) else v
    return None


def table(recs) -> str:
    L = ['| map | N | seed | validation by round (0 = the trained actor) | kept | benchmark list: before -> after | '
         'paired (after - before) | wall (s) | record |', '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    summary = []
    for (m, N), seeds in sorted(recs.items()):
        for s, r in sorted(seeds.items()):
            vals = ', '.join(f'**{c["val"]:.3f}**' if c['round'] == r['kept_round'] else f'{c["val"]:.3f}' for c in r['curve'])
            pd = r['paired_difference']
            L.append(f'| {m} | {N} | {s} | {vals} | {r["kept_round"]} | {r["base"]["mean"]:.2f} -> {r["distilled"]["mean"]:.2f} '
                     f'| {pd["mean"]:+.2f} +- {pd["ci95"]:.2f} | {r["curve"][-1]["wall_s"]:.0f} '
                     f'| [{os.path.basename(r["path"])}]({os.path.basename(r["path"])}) |')
        before = sum(r['base']['mean'] for r in seeds.values()) / len(seeds)
        after = sum(r['distilled']['mean'] for r in seeds.values()) / len(seeds)
        any_rec = next(iter(seeds.values()))
        milp, opt = planner_mean(any_rec, 'milp'), planner_mean(any_rec, 'optimistic')
        summary.append(f'| {m} | {N} | {len(seeds)} | {before:.2f} | {after:.2f} | '
                       + (f'{milp:.2f}' if milp is not None else '') + ' | ' + (f'{opt:.2f}' if opt is not None else '') + ' |')
    return '\n'.join(L + ['', '| map | N | seeds | mean before | mean after | MILP | optimistic SP |',
                          '| --- | --- | --- | --- | --- | --- | --- |'] + summary) + '\n'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='tabulate_distill.py', description=__doc__.split('\n\n')[0])
    ap.add_argument('records', nargs='+', help='trial_distill.py JSON records')
    ap.add_argument('--out', help='markdown file to write (default: print)')
    a = ap.parse_args(argv)
    try:
        recs = load(a.records)
    except (OSError, ValueError, KeyError) as e:
        print(f'tabulate_distill.py: error: {e}', file=sys.stderr)
        return 2
    machines = sorted({json.dumps(r.get('machine', {}).get('cpu_model')) for s in recs.values() for r in s.values()})
    text = ('# Lookahead distillation of the benchmark policies\n\n'
            f'Made by `python scripts/tabulate_distill.py {" ".join(os.path.relpath(p, REPO) for p in sorted(a.records) if not p.endswith("_actor.json"))}` '
            f'from the records of `scripts/trial_distill.py` (each names its command, commit and machine: '
            f'{", ".join(machines)}, 2 cores). Benchmark list: eval seed 7, 1,000 episodes, the same for every '
            'method; validation list: eval seed 11, 1,000 episodes (selects the round kept). Wall: the '
            'distillation (labels, steps, validations), without the final comparison.\n\n' + table(recs))
    if a.out:
        with open(a.out, 'w') as f:
            f.write(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
