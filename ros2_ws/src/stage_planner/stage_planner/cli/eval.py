"""``stage-eval``: mean capture time of a learned policy or a planner on a map, by the one
evaluator (:func:`stage_planner.core.evaluate.evaluate`: same ``--seed``/``--batch`` = same episodes).

    stage-eval --map MAP (--policy FILE.pt | --baseline NAME) [--passable-prob P] [--num-robots N]
               [--horizon T] [--episodes K] [--seed S] [--batch B] [--sample] [--json]
               [--milp-horizon H] [--milp-time-limit S] ... [--lookahead M]

``--baseline`` takes every planner of :mod:`stage_planner.registry`: optimistic, conservative,
random, exact (stationary targets), milp (receding-horizon MILP; its options as ``--milp-*``).
``--lookahead M`` evaluates the rollout lookahead over the chosen policy or planner
(:class:`stage_planner.planners.lookahead.LookaheadPolicy`, at most M graphs per candidate move).
"""
from __future__ import annotations

import dataclasses
import json
import sys
from typing import List, Optional

from topo_map.loader import MapError, add_override_args, load_map, overrides_from_args

from stage_planner.cli.common import OneLineParser, common_passable_prob, fail, passable_probs
from stage_planner.core.evaluate import DEFAULT_BATCH, evaluate
from stage_planner.core.machine import limit_threads
from stage_planner.planners.milp_planner import MilpConfig
from stage_planner.registry import PolicySpecError, planner_names, resolve

MILP_FLAGS = {'horizon': 'h, planning steps per solve', 'time_limit': 'seconds per HiGHS solve',
              'mip_gap': 'relative MIP gap at which HiGHS stops', 'discount': 'discount in the objective',
              'tail_weight': 'weight of the distance-to-remaining-mass tail term',
              'cache_size': 'memoised solutions (0: solve every call)'}


def build_parser() -> OneLineParser:
    ap = OneLineParser(prog='stage-eval', description='Mean capture time of a policy or planner on a map.')
    ap.add_argument('--map', required=True, help='shipped map name or YAML path')
    who = ap.add_mutually_exclusive_group(required=True)
    who.add_argument('--policy', metavar='FILE.pt', help='trained checkpoint with its model card')
    who.add_argument('--baseline', metavar='NAME', help=f'planner: {", ".join(planner_names())}')
    ap.add_argument('--episodes', type=int, default=1000, help='number of episodes (default 1000)')
    ap.add_argument('--seed', type=int, default=0, help='evaluation seed: batch j replays Scenario(seed*1000+j)')
    ap.add_argument('--batch', type=int, default=None,
                    help=f'episodes per batch (default: the smaller of {DEFAULT_BATCH} and --episodes)')
    ap.add_argument('--threads', type=int, default=1, help="threads of torch and numpy's BLAS (default 1: one core per evaluation)")
    ap.add_argument('--sample', action='store_true', help='sample actions instead of greedy')
    ap.add_argument('--swap-capture', action='store_true', help='also count robot/target edge swaps')
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    ap.add_argument('--lookahead', type=int, default=0, metavar='M',
                    help='one-step rollout lookahead over the policy/planner, at most M graphs per candidate '
                         'move: every outcome of the unknown edges if at most M, else M prior draws '
                         '(default 0: off; greedy only)')
    add_override_args(ap)
    g = ap.add_argument_group('MILP planner (--baseline milp)')
    defaults = MilpConfig()
    for name, text in MILP_FLAGS.items():
        v = getattr(defaults, name)
        g.add_argument('--milp-' + name.replace('_', '-'), type=type(v), default=v, metavar=type(v).__name__.upper(),
                       help=f'{text} (default {v})')
    return ap


def milp_config(args) -> MilpConfig:
    return dataclasses.replace(MilpConfig(), **{n: getattr(args, 'milp_' + n) for n in MILP_FLAGS})


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    if args.batch is None:
        args.batch = min(DEFAULT_BATCH, max(1, args.episodes))
    for name in ('episodes', 'batch', 'threads'):
        if getattr(args, name) < 1:
            return fail('stage-eval', f'--{name} must be >= 1, got {getattr(args, name)}')
    if args.lookahead < 0 or (args.lookahead and args.sample):
        return fail('stage-eval', f'--lookahead must be >= 0 (0: off) and is greedy (no --sample), got '
                                  f'{args.lookahead}{" with --sample" if args.sample else ""}')
    limit_threads(args.threads)
    try:
        topo = load_map(args.map, overrides_from_args(args))
    except MapError as e:
        return fail('stage-eval', str(e))
    spec = args.policy if args.policy is not None else 'baseline:' + args.baseline
    try:
        milp = milp_config(args)
        milp.check()
        policy = resolve(spec, topo, milp)
    except (PolicySpecError, ValueError) as e:
        return fail('stage-eval', f'--{"policy" if args.policy is not None else "baseline"}: {e}')
    if args.lookahead:
        from stage_planner.planners.lookahead import LookaheadPolicy
        policy = LookaheadPolicy(topo, policy, args.lookahead)
    try:
        res = evaluate(topo, policy, episodes=args.episodes, seed=args.seed, batch=args.batch,
                       greedy=not args.sample, swap_capture=args.swap_capture)
    except Exception as e:   # invalid actions or a policy crashing: one line, no traceback
        msg = str(e).splitlines()[0] if str(e) else ''
        return fail('stage-eval', f'evaluation of policy {getattr(policy, "name", "?")!r} failed: '
                                  f'{type(e).__name__}: {msg}')
    out = dict(res.to_dict())
    out.update({'map': topo.name, 'map_hash': topo.content_hash(),
                'policy': getattr(policy, 'name', type(policy).__name__),
                'baseline': args.baseline, 'policy_file': args.policy,
                'passable_prob': common_passable_prob(topo), 'passable_probs': passable_probs(topo),
                'num_robots': len(topo.scenario.robots), 'horizon': topo.scenario.horizon,
                'seed': args.seed, 'batch': args.batch, 'greedy': not args.sample,
                'swap_capture': args.swap_capture, 'lookahead': args.lookahead})
    if args.baseline == 'milp':
        out['milp'] = dataclasses.asdict(milp)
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
