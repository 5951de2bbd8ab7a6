#!/usr/bin/env python3
"""Convert shared/reference/graphs/*.json into the shipped topo_map YAML maps (run once; committed).

    python scripts/convert_reference_maps.py [--reference DIR]

OFFICE and MUSEUM have no coordinates in any source: a deterministic layout (topo_map.layout) is
computed here and stored. Horizons are our choice: 20 for the two small maps (every optimal
search ends well before), 30 for OFFICE/MUSEUM (the benchmark issue's T).
"""
import argparse
import json
import os
import sys

from topo_map.layout import metric_layout
from topo_map.loader import dump_map, map_from_dict

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, '..', 'ros2_ws', 'src', 'topo_map', 'topo_map', 'maps')
SETTINGS = {  # name -> (horizon, default passability for "p" placeholders, team size, motion)
    'simple_case': dict(horizon=20, p=0.5),
    'lab_demo': dict(horizon=20, p=0.5),
    'office': dict(horizon=30, p=0.5, robots=2),
    'museum': dict(horizon=30, p=0.5, robots=2),
}


def convert(ref: dict, name: str) -> dict:
    s = SETTINGS[name]
    sc = ref.get('scenario') or ref['benchmark_scenario']
    positions = ref.get('positions')
    if not positions:
        positions = metric_layout(ref['nodes'], [tuple(e) for e in ref['edges']])
    positions = {int(k): v for k, v in positions.items()}
    if 'robot_starts' in sc:
        robots = [{'name': k, 'start': int(v)} for k, v in sc['robot_starts'].items()]
    else:
        robots = [{'name': f'robot{i + 1}', 'start': int(sc['robot_start_node'])} for i in range(s['robots'])]
    motion = 'stationary' if sc['target_motion'] == 'stationary' else 'random_walk'
    return {
        'format': 'stage_topo_map', 'version': 1, 'name': name, 'frame_id': 'map',
        'arrival_radius': 0.3,
        'nodes': [{'id': int(v), 'x': float(positions[v][0]), 'y': float(positions[v][1])} for v in ref['nodes']],
        'edges': [[int(a), int(b)] for a, b in ref['edges']],
        'vulnerable_edges': [{'edge': [int(a), int(b)], 'p': s['p'] if p == 'p' else float(p)}
                             for a, b, p in sc['vulnerable_edges']],
        'scenario': {'robots': robots,
                     'target_prior': {int(k): float(v) for k, v in sc['target_prior'].items()},
                     'target_motion': {'model': motion}, 'horizon': s['horizon']},
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--reference', default=os.path.join(HERE, '..', '..', 'shared', 'reference', 'graphs'))
    args = ap.parse_args(argv)
    for name in SETTINGS:
        src = os.path.join(args.reference, f'{name}.json')
        with open(src) as f:
            ref = json.load(f)
        topo = map_from_dict(convert(ref, name), source=src)  # validates
        header = (f'# {name}: converted from shared/reference/graphs/{name}.json by scripts/convert_reference_maps.py\n'
                  f'# origin: {ref.get("origin", "")}\n')
        if not ref.get('positions'):
            header += '# coordinates: computed by topo_map.layout.metric_layout (no source has any)\n'
        out = os.path.join(OUT, f'{name}.yaml')
        with open(out, 'w') as f:
            f.write(dump_map(topo, header))
        print(f'wrote {os.path.normpath(out)}: {topo.num_nodes} nodes, {len(topo.edges)} edges')
    return 0


if __name__ == '__main__':
    sys.exit(main())
