"""Evaluate a policy on a map: library :func:`evaluate` and the ``stage-eval`` CLI.

Episodes follow :mod:`stage_planner.env` (uncaptured counts T). Reproducible: the env is seeded with
``seed`` and the policy's sampling rng with ``seed + 1``; episodes are run in batches of ``batch``
(the last batch is run full size and cut), so the result depends on (seed, batch, episodes).

    stage-eval --map MAP (--policy FILE.pt | --baseline NAME) [--passable-prob P] [--num-robots N]
               [--horizon T] [--episodes K] [--seed S] [--batch B] [--sample] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import List, Optional

import numpy as np

from topo_map.loader import MapError, add_override_args, load_map, overrides_from_args
from topo_map.map_model import TopoMap

from .env import EnvConfig, SearchEnv
from .policy import Policy
from .stats import EvalResult, mean_ci95


def evaluate(topo: TopoMap, policy: Policy, episodes: int = 1000, seed: int = 0, batch: int = 256,
             greedy: bool = True, swap_capture: bool = False) -> EvalResult:
    """Run ``episodes`` episodes of ``policy`` on ``topo``; mean capture time with a 95% CI."""
    if not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f'episodes must be an integer >= 1, got {episodes!r}')
    if not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f'batch must be an integer >= 1, got {batch!r}')
    t0 = time.time()
    B = int(min(batch, episodes))
    env = SearchEnv(topo, EnvConfig(batch_size=B, seed=int(seed), swap_capture=swap_capture))
    rng = np.random.default_rng(int(seed) + 1)
    times, caps = [], []
    while sum(len(x) for x in times) < episodes:
        obs = env.reset()
        while not env.done.all():
            obs, _, _, _ = env.step(policy.act(obs, rng, greedy=greedy))
        times.append(env.capture_time.copy())
        caps.append(env.captured.copy())
    ct = np.concatenate(times)[:episodes]
    cap = np.concatenate(caps)[:episodes]
    mean, half = mean_ci95(ct)
    return EvalResult(mean_capture_time=mean, ci95=half, capture_rate=float(cap.mean()), episodes=int(episodes),
                      seconds=time.time() - t0, capture_times=ct, captured=cap)


# --------------------------------------------------------------------------- CLI
class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line on stderr, exit 2 (no usage dump)
        sys.stderr.write(f'{self.prog}: error: {message}\n')
        sys.exit(2)


def _fail(msg: str) -> int:
    sys.stderr.write(f'stage-eval: {msg}\n')
    return 2


def _passable_probs(topo: TopoMap):
    return {f'{a}-{b}': float(p) for (a, b), p in topo.vulnerable.items()}


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog='stage-eval', description='Mean capture time of a policy or baseline on a map.')
    ap.add_argument('--map', required=True, help='shipped map name or YAML path')
    who = ap.add_mutually_exclusive_group(required=True)
    who.add_argument('--policy', metavar='FILE.pt', help='trained checkpoint (stage_planner.checkpoint)')
    who.add_argument('--baseline', metavar='NAME', help='rule-based baseline (see stage_planner.baselines)')
    ap.add_argument('--episodes', type=int, default=1000, help='number of episodes (default 1000)')
    ap.add_argument('--seed', type=int, default=0, help='env seed; policy sampling uses seed + 1')
    ap.add_argument('--batch', type=int, default=256, help='episodes stepped together (default 256)')
    ap.add_argument('--sample', action='store_true', help='sample actions instead of greedy')
    ap.add_argument('--swap-capture', action='store_true', help='also count robot/target edge swaps')
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    add_override_args(ap)
    return ap


def _load_policy(args, topo) -> Policy:
    if args.baseline is not None:
        from .baselines import BASELINES
        if args.baseline == 'exact':
            from .exact import ExactPolicy
            return ExactPolicy(topo)
        if args.baseline not in BASELINES:
            raise ValueError(f'unknown baseline {args.baseline!r} (one of {", ".join(sorted(BASELINES))}, exact)')
        return BASELINES[args.baseline]()
    if not os.path.isfile(args.policy):
        raise ValueError(f'--policy: no such checkpoint file {args.policy!r}')
    try:
        from .checkpoint import load_policy   # written by L2; imported lazily
    except ImportError as e:
        raise ValueError(f'--policy needs stage_planner.checkpoint, which is not available ({e})') from None
    try:
        return load_policy(args.policy, topo)
    except Exception as e:  # CheckpointError is one line; anything else is reported as one line too
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ValueError(f'cannot load policy {args.policy!r}: {first}') from None


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    if args.episodes < 1:
        return _fail(f'--episodes must be >= 1, got {args.episodes}')
    if args.batch < 1:
        return _fail(f'--batch must be >= 1, got {args.batch}')
    try:
        topo = load_map(args.map, overrides_from_args(args))
    except MapError as e:
        return _fail(str(e))
    try:
        policy = _load_policy(args, topo)
    except ValueError as e:   # includes ExactError
        return _fail(str(e))
    try:
        res = evaluate(topo, policy, episodes=args.episodes, seed=args.seed, batch=args.batch,
                       greedy=not args.sample, swap_capture=args.swap_capture)
    except Exception as e:   # invalid actions (ValueError) or a policy crashing: one line, no traceback
        msg = str(e).splitlines()[0] if str(e) else ''
        return _fail(f'evaluation of policy {getattr(policy, "name", "?")!r} failed: {type(e).__name__}: {msg}')
    probs = _passable_probs(topo)
    common = sorted(set(probs.values()))
    out = dict(res.to_dict())
    out.update({'map': topo.name, 'map_hash': topo.content_hash(),
                'policy': getattr(policy, 'name', type(policy).__name__),
                'baseline': args.baseline, 'policy_file': args.policy,
                'passable_prob': common[0] if len(common) == 1 else None, 'passable_probs': probs,
                'num_robots': len(topo.scenario.robots), 'horizon': topo.scenario.horizon,
                'seed': args.seed, 'batch': args.batch, 'greedy': not args.sample,
                'swap_capture': args.swap_capture})
    if args.json:
        print(json.dumps(out))
    else:
        print(f'map {out["map"]}  policy {out["policy"]}  passable_prob {out["passable_prob"]}  '
              f'robots {out["num_robots"]}  T {out["horizon"]}')
        print(f'{"episodes":>10} {"mean capture time":>18} {"ci95":>8} {"capture rate":>13} {"seconds":>8}')
        print(f'{res.episodes:>10} {res.mean_capture_time:>18.3f} {res.ci95:>8.3f} {res.capture_rate:>13.3f} '
              f'{res.seconds:>8.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
