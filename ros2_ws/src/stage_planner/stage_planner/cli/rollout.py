"""``stage-rollout``: what a policy does, case by case: each robot's greedy path (node ids), the
capture time, and the case's probability under the map's priors.

    stage-rollout --map MAP (--policy FILE.pt | --baseline NAME) [--passable-prob P] [--num-robots N]
                  [--horizon T] [--edges 3-16:blocked 8-15:passable ...] [--target NODE] [--seed S]
                  [--figure OUT.png] [--json]

Cases: every combination of the statuses (passable / blocked) of the vulnerable edges NOT given with
``--edges`` x every target start node with prior > 0 (or the ``--target`` node; any node of the map
is accepted, a prior-0 one gives weight 0). More than 256 cases is refused: narrow them with
``--edges`` / ``--target``. All cases run together in one environment (batch = number of cases).

Weight of a case = prod over vulnerable edges of (p if passable else 1 - p) x the target's prior; the
weighted mean capture time is sum(w * t) / sum(w) over the cases shown (uncaptured: t = T): with
nothing fixed the weights sum to 1 and, for a stationary target, it is the policy's expected capture
time on the map; with ``--edges`` / ``--target`` it is the mean conditional on them. For a moving
target each case shows ONE sampled walk of the target (printed with the robots' paths; depends on
``--seed`` and on the set of cases run together), so the mean is one sample, not the expectation
(likewise for ``--baseline random``, which samples its moves).

``--figure OUT.png``: one panel per case (at most 16) drawn with :func:`topo_map.render.draw_map`,
each robot's path in its own colour, the target as a star (its walk dotted when it moves).

Bad input (unknown map / edge / node / policy, malformed ``--edges`` item, too many cases): one line
on stderr, exit 2.
"""
from __future__ import annotations

import json
import math
import os
import re
import sys
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from topo_map.loader import MapError, add_override_args, load_map, overrides_from_args
from topo_map.map_model import MOTION_STATIONARY, TopoMap, edge_key

from stage_planner.cli.common import OneLineParser, common_passable_prob, fail, passable_probs
from stage_planner.core.policy import RandomPolicy
from stage_planner.core.rollout import Case, Rollout, count_cases, enumerate_cases, run_cases, summarise
from stage_planner.registry import PolicySpecError, planner_names, resolve

PROG = 'stage-rollout'
MAX_CASES = 256
MAX_PANELS = 16
_EDGE_ITEM = re.compile(r'^\s*(-?\d+)\s*-\s*(-?\d+)\s*:\s*(passable|blocked)\s*$')
ROBOT_COLOURS = ('tab:blue', 'tab:purple', 'tab:brown', 'tab:cyan', 'tab:pink', 'tab:olive', 'black', 'tab:gray')


class InputError(ValueError):
    """A refused command-line value; ``str`` is the one line to print."""


def build_parser() -> OneLineParser:
    ap = OneLineParser(prog=PROG, description='Greedy paths and capture times of a policy, case by case '
                                              '(vulnerable-edge statuses x target start).')
    ap.add_argument('--map', required=True, help='shipped map name or YAML path')
    who = ap.add_mutually_exclusive_group(required=True)
    who.add_argument('--policy', metavar='FILE.pt', help='trained checkpoint with its model card')
    who.add_argument('--baseline', metavar='NAME', help=f'planner: {", ".join(planner_names())}')
    ap.add_argument('--edges', nargs='+', default=[], metavar='A-B:STATUS',
                    help='fix vulnerable edges, e.g. 3-16:blocked 8-15:passable (others: every status)')
    ap.add_argument('--target', type=int, default=None, metavar='NODE',
                    help='target start node (default: every node with prior > 0)')
    ap.add_argument('--seed', type=int, default=0, help='env and policy rng seed (moving targets, ties)')
    ap.add_argument('--figure', metavar='OUT.png', default=None,
                    help=f'write one map panel per case (at most {MAX_PANELS} cases)')
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    add_override_args(ap)
    return ap


def edge_name(e: Tuple[int, int]) -> str:
    return f'{e[0]}-{e[1]}'


def parse_edges(items: Sequence[str], topo: TopoMap) -> Dict[Tuple[int, int], bool]:
    """``['3-16:blocked', ...]`` -> ``{(3, 16): False, ...}``; raises InputError (one line)."""
    vuln = ', '.join(edge_name(e) for e in sorted(topo.vulnerable)) or 'none'
    out: Dict[Tuple[int, int], bool] = {}
    for item in items:
        m = _EDGE_ITEM.match(item)
        if not m:
            raise InputError(f'--edges: malformed item {item!r} (expected A-B:passable or A-B:blocked, '
                             f'e.g. 3-16:blocked)')
        a, b, st = int(m.group(1)), int(m.group(2)), m.group(3)
        key = edge_key(a, b)
        if key not in topo.vulnerable:
            missing = [v for v in (a, b) if not topo.has_node(v)]
            if missing:
                why = f'node {missing[0]} is not in the map'
            elif key in {edge_key(*e) for e in topo.edges}:
                why = 'it is an ordinary edge, always passable'
            else:
                why = 'the map has no such edge'
            raise InputError(f'--edges {item.strip()}: {a}-{b} is not a vulnerable edge of map {topo.name} '
                             f'({why}; vulnerable edges: {vuln})')
        ok = st == 'passable'
        if out.get(key, ok) != ok:
            raise InputError(f'--edges: {edge_name(key)} given as both passable and blocked')
        out[key] = ok
    return out


def check_target(target: Optional[int], topo: TopoMap) -> None:
    if target is not None and not topo.has_node(target):
        ids = sorted(topo.node_ids)
        contiguous = ids == list(range(ids[0], ids[-1] + 1))
        have = f'{ids[0]}..{ids[-1]}' if contiguous else f'{len(ids)} ids in {ids[0]}..{ids[-1]}'
        raise InputError(f'--target {target}: node {target} is not in map {topo.name} (its nodes: {have})')


def build_report(topo: TopoMap, policy, args, cases: Sequence[Case], r: Rollout,
                 fixed: Dict[Tuple[int, int], bool]) -> dict:
    motion = topo.scenario.target_motion.model
    summ = summarise(cases, r)
    names = topo.robot_names
    narrowed = bool(fixed) or args.target is not None
    notes = []
    if isinstance(policy, RandomPolicy):
        notes.append('the policy samples its moves: each case is one sample (seed '
                     f'{args.seed}), the weighted mean a one-sample estimate')
    if args.target is not None and topo.scenario.target_prior.get(args.target, 0.0) <= 0:
        notes.append(f'target node {args.target} has prior 0 under the map: every case has weight 0 '
                     f'(no weighted mean)')
    if motion != MOTION_STATIONARY:
        notes.append(f'the target moves ({motion}): each case is ONE sampled walk of the target (seed {args.seed}), '
                     f'so the weighted mean is a one-sample estimate, not the expected capture time')
    if narrowed and summ.total_weight > 0:
        notes.append(f'cases narrowed by --edges/--target (total weight {summ.total_weight:.4g}): the weighted mean '
                     f'is conditional on them')
    rows = []
    for b, c in enumerate(cases):
        rows.append({'edges': {edge_name(e): 'passable' if ok else 'blocked' for e, ok in c.edges},
                     'target': c.target, 'target_prior': c.target_prior, 'weight': c.weight,
                     'captured': bool(r.captured[b]), 'capture_time': int(r.capture_time[b]),
                     'robot_paths': {names[i]: r.robot_paths[b][i] for i in range(len(names))},
                     'target_path': r.target_paths[b]})
    mean = summ.mean_capture_time
    return {'map': topo.name, 'map_hash': topo.content_hash(), 'policy': policy_label(policy),
            'baseline': args.baseline, 'policy_file': args.policy,
            'passable_prob': common_passable_prob(topo), 'passable_probs': passable_probs(topo),
            'robots': {rb.name: rb.start for rb in topo.scenario.robots}, 'num_robots': len(names),
            'horizon': topo.scenario.horizon, 'target_motion': motion, 'seed': args.seed,
            'fixed_edges': {edge_name(e): 'passable' if ok else 'blocked' for e, ok in sorted(fixed.items())},
            'fixed_target': args.target, 'num_cases': len(cases), 'cases': rows,
            'total_weight': round(summ.total_weight, 12),
            'weighted_mean_capture_time': None if mean is None else round(mean, 10),
            'weighted_capture_rate': None if summ.capture_rate is None else round(summ.capture_rate, 10),
            # the policy's expected capture time on the map: every case, stationary target, deterministic policy
            'weighted_mean_is_expectation': (motion == MOTION_STATIONARY and mean is not None and not narrowed
                                             and not isinstance(policy, RandomPolicy)),
            'notes': notes}


def policy_label(policy) -> str:
    return getattr(policy, 'name', type(policy).__name__)


def format_report(out: dict) -> str:
    stationary = out['target_motion'] == MOTION_STATIONARY
    robots = ' '.join(f'{n}@{s}' for n, s in out['robots'].items())
    vuln = ' '.join(f'{e} p={p:.4g}' for e, p in out['passable_probs'].items()) or 'none'
    lines = [f'map {out["map"]}  policy {out["policy"]}  robots {robots}  T {out["horizon"]}  '
             f'target {out["target_motion"]}  seed {out["seed"]}',
             f'vulnerable edges: {vuln}',
             f'{out["num_cases"]} case{"s" if out["num_cases"] != 1 else ""}', '']
    width = max(len(n) for n in out['robots']) if out['robots'] else 5
    n = out['num_cases']
    for k, c in enumerate(out['cases'], 1):
        st = ', '.join(f'{e} {s}' for e, s in c['edges'].items()) or 'no vulnerable edges'
        res = f'captured at t={c["capture_time"]}' if c['captured'] else f'NOT captured (t={c["capture_time"]} = T)'
        lines.append(f'case {k}/{n}: {st}; target {c["target"]} (prior {c["target_prior"]:.4g}); '
                     f'weight {c["weight"]:.4g}; {res}')
        for name, path in c['robot_paths'].items():
            lines.append(f'  {name:<{width}}  {" ".join(map(str, path))}')
        if not stationary:
            lines.append(f'  {"target":<{width}}  {" ".join(map(str, c["target_path"]))}')
    lines.append('')
    wm = out['weighted_mean_capture_time']
    if wm is None:
        lines.append(f'weighted mean capture time: n/a (total weight {out["total_weight"]:.4g})')
    else:
        lines.append(f'weighted mean capture time {wm:.3f} over {n} case{"s" if n != 1 else ""} '
                     f'(sum w*t / sum w, total weight {out["total_weight"]:.4g}); weighted capture rate '
                     f'{out["weighted_capture_rate"]:.3f}'
                     + (': the expected capture time of this policy on the map'
                        if out['weighted_mean_is_expectation'] else ''))
    lines += [f'note: {t}' for t in out['notes']]
    return '\n'.join(lines)


def plot_cases(topo: TopoMap, out: dict, path: str) -> None:
    """One panel per case: the map (edge statuses coloured), each robot's path, the target."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from topo_map.render import draw_map

    cases = out['cases']
    n = len(cases)
    ncols = int(math.ceil(math.sqrt(n)))
    nrows = int(math.ceil(n / ncols))
    xy = topo.positions()
    span = np.ptp(xy, axis=0) + 2.0
    pw = 5.0
    ph = float(np.clip(pw * span[1] / max(span[0], 1e-6), 2.8, 6.5))
    fig, axes = plt.subplots(nrows, ncols, figsize=(pw * ncols, ph * nrows + 1.0), squeeze=False,
                             layout='constrained')
    pos = {nd.id: np.array([nd.x, nd.y]) for nd in topo.nodes}
    lengths = [np.linalg.norm(pos[a] - pos[b]) for a, b in topo.edges]
    step = 0.05 * (float(np.median(lengths)) if lengths else 1.0)
    names = list(out['robots'])
    stationary = out['target_motion'] == MOTION_STATIONARY
    for k, ax in enumerate(axes.ravel()):
        if k >= n:
            ax.axis('off')
            continue
        c = cases[k]
        status = {tuple(int(v) for v in e.split('-')): s for e, s in c['edges'].items()}
        draw_map(ax, topo, status=status, show_prior=True)
        for i, name in enumerate(names):
            p = np.array([pos[v] for v in c['robot_paths'][name]]) + (i - (len(names) - 1) / 2) * step
            colour = ROBOT_COLOURS[i % len(ROBOT_COLOURS)]
            ax.plot(p[:, 0], p[:, 1], '-', color=colour, lw=2.6, alpha=0.85, zorder=1.8)
            ax.plot(p[-1:, 0], p[-1:, 1], 'o', color=colour, ms=6, zorder=6)
        t = np.array([pos[v] for v in c['target_path']])
        if not stationary:
            ax.plot(t[:, 0], t[:, 1], ':', color='crimson', lw=1.8, alpha=0.9, zorder=5)
            ax.plot(t[-1:, 0], t[-1:, 1], 'x', color='crimson', ms=8, mew=2, zorder=7)
        ax.scatter(t[:1, 0], t[:1, 1], marker='*', s=320, color='gold', edgecolors='crimson', linewidths=1.2,
                   zorder=7)
        st = ', '.join(f'{e} {s}' for e, s in c['edges'].items()) or 'no vulnerable edges'
        res = f't={c["capture_time"]}' if c['captured'] else f'not captured (T={c["capture_time"]})'
        ax.set_title(f'{st}; target {c["target"]}\nweight {c["weight"]:.3g}; {res}', fontsize=8)
    handles = [Line2D([], [], color=ROBOT_COLOURS[i % len(ROBOT_COLOURS)], lw=2.2, marker='o', markevery=[-1],
                      label=f'{name} (start {out["robots"][name]}; dot: end)') for i, name in enumerate(names)]
    handles.append(Line2D([], [], color='crimson', ls='' if stationary else ':', marker='*', markersize=13,
                          markerfacecolor='gold', label='target' if stationary else 'target start, walk (x: end)'))
    fig.legend(handles=handles, loc='outside lower center', ncol=min(len(handles), 4), fontsize=8, frameon=False)
    fig.suptitle(f'stage-rollout: {out["policy"]} on {out["map"]} ({n} case{"s" if n != 1 else ""}; '
                 f'dashed edges vulnerable: green passable, red blocked)', fontsize=10)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        topo = load_map(args.map, overrides_from_args(args))
    except MapError as e:
        return fail(PROG, str(e))
    try:
        fixed = parse_edges(args.edges, topo)
        check_target(args.target, topo)
    except InputError as e:
        return fail(PROG, str(e))
    n_cases, n_free, n_targets = count_cases(topo, fixed, args.target)
    if n_cases > MAX_CASES:
        return fail(PROG, f'{n_cases} cases (2^{n_free} statuses of the vulnerable edges not given x '
                          f'{n_targets} target nodes) is more than {MAX_CASES}: fix edge statuses with '
                          f'--edges A-B:passable|blocked and/or the target with --target NODE')
    if args.figure is not None:
        d = os.path.dirname(os.path.abspath(args.figure))
        if not os.path.isdir(d):
            return fail(PROG, f'--figure {args.figure}: directory {d} does not exist')
    spec = args.policy if args.policy is not None else 'baseline:' + args.baseline
    try:
        policy = resolve(spec, topo)
    except PolicySpecError as e:
        return fail(PROG, f'--{"policy" if args.policy is not None else "baseline"}: {e}')
    name = policy_label(policy)
    cases = enumerate_cases(topo, fixed, args.target)
    try:
        r = run_cases(topo, policy, cases, seed=args.seed)
    except Exception as e:   # invalid actions or a policy crashing: one line, no traceback
        msg = str(e).splitlines()[0] if str(e) else ''
        return fail(PROG, f'rollout of policy {name!r} failed: {type(e).__name__}: {msg}')
    out = build_report(topo, policy, args, cases, r, fixed)
    try:
        print(json.dumps(out) if args.json else format_report(out), flush=True)
    except BrokenPipeError:      # `stage-rollout ... | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    if args.figure is not None:
        if len(cases) > MAX_PANELS:
            return fail(PROG, f'--figure: {len(cases)} cases is more than {MAX_PANELS} panels: narrow them with '
                              f'--edges/--target (no figure written)')
        plot_cases(topo, out, args.figure)
        print(f'{PROG}: wrote {args.figure}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
