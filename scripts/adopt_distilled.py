#!/usr/bin/env python3
"""Adopt distillations made by ``scripts/trial_distill.py`` as the benchmark's STAGE policies.

The benchmark (``scripts/run_benchmarks.py``) distils each STAGE policy-gradient checkpoint with the
recipe's settings (``stage_planner.learning.distill``); a trial that ran the same distillation of
the same checkpoint has already computed that result. For each record given, this script checks

* the trial's settings are the recipe's (``distill_*`` fields of ``train_default.yaml``, the rows
  per step, the validation batch);
* the checkpoint it distilled is byte for byte the benchmark's policy-gradient checkpoint (the
  SHA-256 in the kept actor's card, or for a record without one, the file at the record's commit);
* no wall-time budget can have cut its labelling (trials before the library stage had one: the
  last round ended before it could apply);
* the kept actor scores the record's validation value for its round, re-evaluated here;

then writes ``policies/<map>/stage_n<N>_s<seed>.pt`` exactly as the benchmark's own distillation
would (``run_benchmarks.save_distilled``; the policy-gradient checkpoint moves to ``..._pg.pt``
first). A record that fails a check is named with the reason and nothing is written for it.

    python scripts/adopt_distilled.py results/learner_trials/distill_*_g005_kl1.json
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))   # run_benchmarks, beside this script
import run_benchmarks as rb  # noqa: E402

POLICY = re.compile(r'^policies/(?P<map>[\w-]+)/stage_n(?P<n>\d+)_s(?P<seed>\d+)\.pt$')


def check_record(rec: dict, actor_path: str, bench: rb.BenchConfig):
    """``(map, N, seed, tc)`` of a record the benchmark can adopt; raises ValueError naming why not."""
    from stage_planner.learning.checkpoint import file_sha256, read_card
    from stage_planner.learning.distill import VAL_BATCH, distill_settings
    from stage_planner.learning.train import DEMO_BUDGET_SHARE
    c = rec['config']
    m = POLICY.match(c['policy'])
    if not m:
        raise ValueError(f'distilled {c["policy"]}, not a benchmark STAGE checkpoint policies/<map>/stage_n<N>_s<seed>.pt')
    map_name, N, seed = m['map'], int(m['n']), int(m['seed'])
    if c['map'] != map_name or c['num_robots'] != N or c['horizon'] != bench.horizon:
        raise ValueError(f'its map/team size/horizon ({c["map"]}, {c["num_robots"]}, {c["horizon"]}) are not the checkpoint\'s benchmark configuration')
    tc = rb.learned_config(bench, map_name, 'stage', seed)
    trial = {'distill_rounds': c['rounds'], 'distill_samples': c['samples'], 'distill_min_gain': c['min_gain'],
             'distill_demo_episodes': c['demo_episodes'], 'distill_steps': c['steps'], 'distill_lr': c['lr'],
             'distill_anchor_kl': c['anchor_kl'], 'distill_val_episodes': c['val_episodes'],
             'distill_val_seed': c['val_seed'], 'distill_seed': c['seed'], 'imitation_rows': c['rows']}
    want = distill_settings(tc)
    diff = sorted(k for k in want if trial[k] != want[k])
    if diff or c['eval_batch'] != VAL_BATCH:
        raise ValueError('settings differ from the recipe\'s: ' + ', '.join(f'{k} {trial[k]} vs {want[k]}' for k in diff)
                         + (f' validation batch {c["eval_batch"]} vs {VAL_BATCH}' if c['eval_batch'] != VAL_BATCH else ''))
    final = rb.policy_path(bench, map_name, N, 'stage', seed)
    rb.move_pg_checkpoint(final, tc)
    src = rb.pg_path(final, tc)
    if not rb.trained_with(src, tc):
        raise ValueError(f'{rb.repo_path(src)} is not a policy-gradient checkpoint of this recipe')
    sha = (read_card(actor_path).get('distill') or {}).get('source_sha256') if os.path.isfile(actor_path) else None
    if sha is None:          # a record from before the kept actor named its source: the file at the record's commit
        blob = subprocess.run(['git', 'show', f'{rec["git_commit"]}:{c["policy"]}'], cwd=rb.REPO, capture_output=True)
        if blob.returncode != 0:
            raise ValueError(f'{c["policy"]} is not in commit {rec["git_commit"]}: {blob.stderr.decode().strip()}')
        sha = hashlib.sha256(blob.stdout).hexdigest()
    if sha != file_sha256(src):
        raise ValueError(f'it distilled another checkpoint than {rb.repo_path(src)} (SHA-256 differs)')
    budget_s = 60.0 * float(read_card(src)['train_config']['max_minutes']) * DEMO_BUDGET_SHARE
    if rec['curve'][-1]['wall_s'] >= budget_s:
        raise ValueError(f'its last round ended at {rec["curve"][-1]["wall_s"]:.0f} s, past the {budget_s:.0f}-s labelling '
                         'budget trials had then: its labels may have been cut')
    return map_name, N, seed, tc


def adopt(path: str, bench: rb.BenchConfig) -> str:
    from stage_planner.core.evaluate import evaluate
    from stage_planner.core.observation import MapStatic
    from stage_planner.learning.checkpoint import load_checkpoint
    from stage_planner.learning.distill import VAL_BATCH
    from stage_planner.learning.learned_policy import LearnedPolicy
    with open(path) as f:
        rec = json.load(f)
    actor_path = os.path.splitext(path)[0] + '_actor.pt'
    map_name, N, seed, tc = check_record(rec, actor_path, bench)
    topo = rb.topo_for(map_name, N, bench.horizon)
    final = rb.policy_path(bench, map_name, N, 'stage', seed)
    src = rb.pg_path(final, tc)
    kept = rec['kept_round']
    actor = load_checkpoint(actor_path if kept > 0 else src, topo)[0]
    v = evaluate(topo, LearnedPolicy(actor, MapStatic.from_topo(topo)), tc.distill_val_episodes,
                 tc.distill_val_seed, VAL_BATCH).mean_capture_time
    if abs(v - rec['curve'][kept]['val']) > 1e-9:
        raise ValueError(f'the kept actor scores {v:.4f} on the validation list, the record says '
                         f'{rec["curve"][kept]["val"]:.4f} for round {kept}')
    res = {'state_dict': actor.state_dict(), 'kept_round': kept, 'curve': rec['curve'],
           'wall_s': rec['curve'][-1]['wall_s']}
    rb.save_distilled(final, src, tc, topo, res)
    return f'{rb.repo_path(final)}: round {kept} of {path} (validation {v:.3f})'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='adopt_distilled.py', description=__doc__.split('\n\n')[0])
    ap.add_argument('records', nargs='+', help='trial_distill.py JSON records')
    a = ap.parse_args(argv)
    from stage_planner.core.machine import limit_threads
    limit_threads(1)
    bench, bad = rb.parse_args([]), 0
    for path in a.records:
        try:
            print(adopt(path, bench))
        except (ValueError, OSError, KeyError) as e:
            print(f'adopt_distilled.py: {path}: not adopted: {e}', file=sys.stderr)
            bad += 1
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
