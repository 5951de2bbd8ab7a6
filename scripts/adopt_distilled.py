#!/usr/bin/env python3
"""Adopt distillations made by ``scripts/trial_distill.py`` as the benchmark's STAGE policies.

The benchmark (``scripts/run_benchmarks.py``) distils each STAGE policy-gradient checkpoint with the
recipe's settings (``stage_planner.learning.distill``); a trial that ran the same distillation of
the same checkpoint has already computed that result. For each record given, this script checks

* the trial's settings are the recipe's (``distill_*`` fields of ``train_default.yaml``, the rows
  per step, the validation batch);
* the checkpoint it distilled is byte for byte the benchmark's policy-gradient checkpoint (the
  SHA-256 in the kept actor's card, or for a record without one, the file at the record's commit);
* no wall-time budget can have cut its labelling (trials from before the library stage had one:
  their last round must have ended before it could apply);
* the kept actor scores the record's validation value for its round, re-evaluated here;

then writes ``policies/<map>/stage_n<N>_s<seed>.pt`` exactly as the benchmark's own distillation
would (``stage_planner.learning.distill.save_distilled``; the policy-gradient checkpoint moves to ``..._pg.pt``
first). A record that fails a check is named with the reason and nothing is written for it.

    python scripts/adopt_distilled.py results/learner_trials/distill_*_g005_kl1*.json [run_benchmarks flags]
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

POLICY = re.compile(r'^stage_n(?P<n>\d+)_s(?P<seed>\d+)(_pg)?\.pt$')


def check_record(rec: dict, actor_path: str, bench: rb.BenchConfig):
    """``(map, N, seed, tc)`` of a record the benchmark can adopt; raises ValueError naming why not."""
    from stage_planner.learning.checkpoint import file_sha256, read_card
    from stage_planner.learning.distill import VAL_BATCH, distill_settings
    from stage_planner.learning.train import DEMO_BUDGET_SHARE
    c = rec['config']
    m = POLICY.match(os.path.basename(c['policy']))
    map_name, N, seed = c['map'], int(m['n']) if m else -1, int(m['seed']) if m else -1
    final = rb.policy_path(bench, map_name, N, 'stage', seed)
    tc = rb.learned_config(bench, map_name, 'stage', seed)
    given = os.path.realpath(os.path.join(rb.REPO, c['policy']))
    if not m or given not in (os.path.realpath(final), os.path.realpath(rb.pg_path(final, tc))):
        raise ValueError(f'it distilled {c["policy"]}, not a STAGE checkpoint of this benchmark '
                         f'(<policies>/<map>/stage_n<N>_s<seed>[_pg].pt)')
    if c['num_robots'] != N or c['horizon'] != bench.horizon:
        raise ValueError(f'its team size / horizon ({c["num_robots"]}, {c["horizon"]}) are not the checkpoint\'s '
                         f'benchmark configuration (N={N}, T={bench.horizon})')
    trial = {'distill_rounds': c['rounds'], 'distill_samples': c['samples'], 'distill_min_gain': c['min_gain'],
             'distill_demo_episodes': c['demo_episodes'], 'distill_steps': c['steps'], 'distill_lr': c['lr'],
             'distill_anchor_kl': c['anchor_kl'], 'distill_val_episodes': c['val_episodes'],
             'distill_val_seed': c['val_seed'], 'distill_seed': c['seed'], 'imitation_rows': c['rows']}
    want = distill_settings(tc)
    diff = sorted(k for k in want if trial[k] != want[k])
    if diff or c['eval_batch'] != VAL_BATCH:
        raise ValueError('settings differ from the recipe\'s: ' + ', '.join(f'{k} {trial[k]} vs {want[k]}' for k in diff)
                         + (f' validation batch {c["eval_batch"]} vs {VAL_BATCH}' if c['eval_batch'] != VAL_BATCH else ''))
    src = rb.pg_path(final, tc)
    if not os.path.exists(src):
        src = final              # not moved yet: adopt() moves it once every check has passed
    if not rb.trained_with(src, tc):
        raise ValueError(f'{rb.repo_path(src)} is not a policy-gradient checkpoint of this recipe')
    sha = (read_card(actor_path).get('distill') or {}).get('source_sha256') if os.path.isfile(actor_path) else None
    library = sha is not None        # made by stage_planner.learning.distill, which no wall-time budget cuts
    if not library:          # a record from before the kept actor named its source: the file at the record's commit
        # (a '-dirty' commit: the committed file; adopt() also re-scores it on the validation list)
        commit = rec['git_commit'].removesuffix('-dirty')
        blob = subprocess.run(['git', 'show', f'{commit}:{c["policy"]}'], cwd=rb.REPO, capture_output=True)
        if blob.returncode != 0:
            raise ValueError(f'{c["policy"]} is not in commit {commit}: {blob.stderr.decode().strip()}')
        sha = hashlib.sha256(blob.stdout).hexdigest()
    if sha != file_sha256(src):
        raise ValueError(f'it distilled another checkpoint than {rb.repo_path(src)} (SHA-256 differs)')
    budget_s = 60.0 * float(read_card(src)['train_config']['max_minutes']) * DEMO_BUDGET_SHARE
    if not library and rec['curve'][-1]['wall_s'] >= budget_s:
        raise ValueError(f'its last round ended at {rec["curve"][-1]["wall_s"]:.0f} s, past the {budget_s:.0f}-s labelling '
                         'budget trials had then: its labels may have been cut')
    return map_name, N, seed, tc, src


def adopt(path: str, bench: rb.BenchConfig) -> str:
    from stage_planner.core.evaluate import evaluate
    from stage_planner.core.observation import MapStatic
    from stage_planner.learning.checkpoint import load_checkpoint
    from stage_planner.learning.distill import VAL_BATCH, save_distilled
    from stage_planner.learning.learned_policy import LearnedPolicy
    with open(path) as f:
        rec = json.load(f)
    actor_path = os.path.splitext(path)[0] + '_actor.pt'
    map_name, N, seed, tc, src = check_record(rec, actor_path, bench)
    topo = rb.topo_for(map_name, N, bench.horizon)
    kept = rec['kept_round']
    # the checkpoint distilled and the actor kept both score what the record says on the validation list
    for rnd, path_ in ((0, src), (kept, actor_path if kept > 0 else src)):
        actor = load_checkpoint(path_, topo)[0]
        v = evaluate(topo, LearnedPolicy(actor, MapStatic.from_topo(topo)), tc.distill_val_episodes,
                     tc.distill_val_seed, VAL_BATCH).mean_capture_time
        if abs(v - rec['curve'][rnd]['val']) > 1e-9:
            raise ValueError(f'{rb.repo_path(path_)} scores {v:.4f} on the validation list, the record says '
                             f'{rec["curve"][rnd]["val"]:.4f} for round {rnd}')
    final = rb.policy_path(bench, map_name, N, 'stage', seed)
    rb.move_pg_checkpoint(final, tc)
    res = {'state_dict': actor.state_dict(), 'kept_round': kept, 'curve': rec['curve'],
           'wall_s': rec['curve'][-1]['wall_s']}
    save_distilled(final, rb.pg_path(final, tc), tc, topo, res)
    return f'{rb.repo_path(final)}: round {kept} of {path} (validation {v:.3f})'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='adopt_distilled.py', description=__doc__.split('\n\n')[0],
                                 epilog='Other flags are the benchmark\'s (run_benchmarks.py: --policies, '
                                        '--train-config, --smoke, ...): the benchmark that adopts them.')
    ap.add_argument('records', nargs='+', help='trial_distill.py JSON records')
    a, rest = ap.parse_known_args(argv)
    try:
        bench, _ = rb.parse_args(rest)
    except rb.UsageError as e:
        print(f'adopt_distilled.py: error: {e}', file=sys.stderr)
        return 2
    from stage_planner.core.machine import limit_threads
    limit_threads(1)
    bad = 0
    for path in a.records:
        try:
            print(adopt(path, bench))
        except (ValueError, OSError, KeyError) as e:
            print(f'adopt_distilled.py: {path}: not adopted: {e}', file=sys.stderr)
            bad += 1
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
