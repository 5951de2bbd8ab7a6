"""``topo-map``: validate, render and convert STAGE topological maps.

    topo-map validate MAP [MAP ...]        one-line summary per valid map; exit 1 on the first bad one
    topo-map render MAP --out FILE.png
    topo-map export-rmf MAP --out FILE.yaml
    topo-map import-rmf RMF.yaml --out MAP.yaml [--level L1] [--scenario FILE]
    topo-map show MAP                       the map as canonical YAML (after overrides)

MAP is a path or a shipped map name (simple_case, lab_demo, office, museum). Scenario overrides
(--passable-prob, --num-robots, --horizon) apply to every sub-command that reads a MAP.
Errors are one line on stderr (``FILE: ENTRY: what is wrong``) and a non-zero exit, never a traceback.
"""
from __future__ import annotations

import argparse
import sys

import yaml

from .loader import MapError, add_override_args, dump_map, load_map, overrides_from_args


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse would print usage first)
        print(f'topo-map: {message}', file=sys.stderr)
        sys.exit(2)


def summary(topo) -> str:
    sc = topo.scenario
    robots = ', '.join(f'{r.name}@{r.start}' for r in sc.robots)
    return (f'{topo.source}: ok: {topo.name}: {topo.num_nodes} nodes, {len(topo.edges)} edges, '
            f'{len(topo.vulnerable)} vulnerable; robots {robots}; target {sc.target_motion.model} over '
            f'{len(sc.target_prior)} nodes; T={sc.horizon}')


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog='topo-map', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest='cmd', required=True, parser_class=_Parser)
    v = sub.add_parser('validate', help='check maps')
    v.add_argument('maps', nargs='+')
    add_override_args(v)
    r = sub.add_parser('render', help='draw a map to PNG')
    r.add_argument('map')
    r.add_argument('--out', required=True)
    add_override_args(r)
    e = sub.add_parser('export-rmf', help='write an Open-RMF nav graph')
    e.add_argument('map')
    e.add_argument('--out', required=True)
    e.add_argument('--level', default='L1')
    add_override_args(e)
    i = sub.add_parser('import-rmf', help='read an Open-RMF nav graph')
    i.add_argument('rmf')
    i.add_argument('--out', required=True)
    i.add_argument('--level', default=None)
    i.add_argument('--scenario', default=None, help="YAML file with a 'scenario:' block")
    s = sub.add_parser('show', help='print the canonical map YAML')
    s.add_argument('map')
    add_override_args(s)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.cmd == 'validate':
            ov = overrides_from_args(args)
            for m in args.maps:
                print(summary(load_map(m, ov)))
        elif args.cmd == 'render':
            from .render import render_map
            render_map(load_map(args.map, overrides_from_args(args)), args.out)
            print(f'wrote {args.out}')
        elif args.cmd == 'export-rmf':
            from .rmf import to_rmf
            doc = to_rmf(load_map(args.map, overrides_from_args(args)), args.level)
            with open(args.out, 'w') as f:
                yaml.safe_dump(doc, f, sort_keys=False)
            print(f'wrote {args.out}')
        elif args.cmd == 'import-rmf':
            from .rmf import load_rmf
            topo = load_rmf(args.rmf, args.level, args.scenario)
            with open(args.out, 'w') as f:
                f.write(dump_map(topo, f'# imported from Open-RMF nav graph {args.rmf}\n'))
            print(summary(topo).replace(f'{topo.source}: ', f'{args.out}: ', 1))
        elif args.cmd == 'show':
            sys.stdout.write(dump_map(load_map(args.map, overrides_from_args(args))))
    except MapError as e:
        print(str(e), file=sys.stderr)
        return 1
    except OSError as e:
        print(f'topo-map: {e}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
