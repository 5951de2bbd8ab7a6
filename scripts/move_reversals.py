"""How often each method's robots undo their last move (A -> B -> A) on the benchmark's episodes.

    python scripts/move_reversals.py [--maps office museum] [--team-sizes 2 3 4 5] [--episodes 200]
                                     [--out results/move_reversals.md]

For every (map, N): the benchmark's STAGE policies (``policies/<map>/stage_n<N>_s<seed>.pt``, every
seed found), the receding-horizon MILP and the optimistic planner play the first ``--episodes``
episodes of the benchmark's shared list (eval seed 7, batches of 50, T = 30, greedy), and every
move that follows a move is counted; a reversal is such a move back to the node the robot left one
step before. Reversals are not wrong in themselves (a dead end is left the way it was entered),
but a policy that plays near-tied moves greedily turns back and forth between two plans where a
planner that commits to a plan for several steps does not. Also prints each run's mean capture
time on those episodes. Writes ``--out`` (markdown) and ``--out`` with ``.json``; a run already in
the JSON (same map, N, method, episodes) is not run again.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import sys
import time
from typing import Dict, List

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))   # run_benchmarks, beside this script
import run_benchmarks as rb  # noqa: E402

REPO = rb.REPO
_BENCH = rb.BenchConfig()         # the benchmark's episode list: its eval seed, batch and horizon
EVAL_SEED, EVAL_BATCH, HORIZON = _BENCH.eval_seed, _BENCH.eval_batch, _BENCH.horizon


def reversals(topo, policy, episodes: int, seed: int = EVAL_SEED, batch: int = EVAL_BATCH) -> Dict[str, float]:
    """Moves following a move, how many of them go back to the node left one step before, and the
    mean capture time, over the first ``episodes`` of the list ``(seed, batch)`` (as evaluate()
    plays them: same resets, policy rng ``default_rng(seed + 1)``)."""
    from stage_planner.core.evaluate import episode_batches
    from stage_planner.core.policy import play_out
    rng = np.random.default_rng(seed + 1)
    moves, back, times = [], [], []           # per episode
    for env, obs in episode_batches(topo, -(-episodes // batch), seed, batch):
        hist = [env.knowledge.positions.copy()]          # [B, N] per step; -1 once an episode is over
        play_out(env, obs, policy, rng, True,
                 lambda env, live: hist.append(np.where(live[:, None], env.knowledge.positions, -1)))
        h = np.stack(hist)                                # [t, B, N]
        on = (h[2:] >= 0) & (h[1:-1] >= 0)
        moved = on & (h[2:] != h[1:-1]) & (h[1:-1] != h[:-2])
        moves.append(moved.sum(axis=(0, 2)))
        back.append((moved & (h[2:] == h[:-2])).sum(axis=(0, 2)))
        times.append(env.capture_time.copy())
    m, b = int(np.concatenate(moves)[:episodes].sum()), int(np.concatenate(back)[:episodes].sum())
    return {'moves': m, 'reversals': b, 'share': b / max(m, 1),
            'mean_capture_time': float(np.concatenate(times)[:episodes].mean())}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog='move_reversals.py', description=__doc__.split('\n')[0])
    ap.add_argument('--maps', nargs='+', default=['office', 'museum'])
    ap.add_argument('--team-sizes', nargs='+', type=int, default=[2, 3, 4, 5])
    ap.add_argument('--episodes', type=int, default=200, help='first episodes of the benchmark list')
    ap.add_argument('--policies', default=os.path.join(REPO, 'policies'), help='the benchmark\'s policies dir')
    ap.add_argument('--out', default=os.path.join(REPO, 'results', 'move_reversals.md'))
    ap.error = lambda msg: (_ for _ in ()).throw(ValueError(msg))
    a = ap.parse_args(argv)
    if a.episodes < 1:
        raise ValueError(f'--episodes must be >= 1, got {a.episodes}')
    if any(n < 1 for n in a.team_sizes):
        raise ValueError(f'--team-sizes must be >= 1, got {a.team_sizes}')
    return a


def main(argv=None) -> int:
    from topo_map.loader import MapError
    try:
        a = parse_args(argv)
        topos = {(m, N): rb.topo_for(m, N, HORIZON) for m in a.maps for N in a.team_sizes}
    except (ValueError, MapError) as e:
        print(f'move_reversals.py: error: {e}', file=sys.stderr)
        return 2
    from stage_planner.runtime.planner_config import load_policy_spec
    jpath = os.path.splitext(a.out)[0] + '.json'
    done: Dict[str, dict] = json.load(open(jpath)) if os.path.isfile(jpath) else {}
    for (m, N), topo in topos.items():
        name = os.path.splitext(os.path.basename(m))[0]
        # the benchmark's STAGE policies (not the policy-gradient checkpoints beside them, ``_pg.pt``)
        runs = sorted(p for p in glob.glob(os.path.join(a.policies, name, f'stage_n{N}_s*.pt'))
                      if re.fullmatch(rf'stage_n{N}_s\d+\.pt', os.path.basename(p))) + ['baseline:milp', 'baseline:optimistic']
        for spec in runs:
            who = os.path.relpath(spec, REPO) if spec.endswith('.pt') else spec
            key = f'{name}|{N}|{who}|{a.episodes}'
            if key in done:
                continue
            t0 = time.perf_counter()
            res = reversals(topo, load_policy_spec(spec, topo), a.episodes)
            done[key] = dict(res, map=name, team_size=N, method=who, episodes=a.episodes,
                             seconds=time.perf_counter() - t0)
            print(f'{key}: {res["reversals"]} of {res["moves"]} moves reversed ({100 * res["share"]:.1f} %), '
                  f'mean capture time {res["mean_capture_time"]:.2f}', file=sys.stderr, flush=True)
            os.makedirs(os.path.dirname(os.path.abspath(jpath)), exist_ok=True)
            with open(jpath + '.tmp', 'w') as f:
                json.dump(done, f, indent=1)
            os.replace(jpath + '.tmp', jpath)
    from stage_planner.core.machine import describe, git_commit, invocation
    L = ['# Move reversals (A -> B -> A) on the benchmark\'s episodes', '',
         f'Written by `{invocation("move_reversals.py", argv)}` (commit {git_commit(REPO)[:12]}); machine: '
         f'{describe()}; the runs in the JSON took {sum(r["seconds"] for r in done.values()):.0f} s. The first {a.episodes} episodes of the benchmark\'s list (eval '
         f'seed {EVAL_SEED}, batches of {EVAL_BATCH}, T = {HORIZON}), greedy. "moves": robot moves that follow a '
         'move; "reversed": those that go back to the node left one step before. The MILP stops each solve '
         'at 1 s with its incumbent, so its moves and mean depend on how loaded the machine was (benchmarks.md '
         'has its benchmark run); the others are deterministic.', '',
         '| map | N | method | reversed / moves | share | mean capture time |', '|---|---|---|---|---|---|']
    for r in sorted(done.values(), key=lambda r: (r['map'], r['team_size'], r['method'])):
        if r['episodes'] == a.episodes and (r['map'], r['team_size']) in {
                (os.path.splitext(os.path.basename(m))[0], N) for m, N in topos}:
            L.append(f'| {r["map"]} | {r["team_size"]} | {r["method"]} | {r["reversals"]} / {r["moves"]} | '
                     f'{100 * r["share"]:.1f} % | {r["mean_capture_time"]:.2f} |')
    with open(a.out, 'w') as f:
        f.write('\n'.join(L) + '\n')
    print(f'move_reversals.py: wrote {a.out}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
