"""Import from / export to an Open-RMF nav-graph YAML.

RMF nav graph (as written by rmf_building_map_tools)::

    building_name: lab
    levels:
      L1:
        vertices:
          - [x, y, {name: "n1", ...}]
        lanes:
          - [i, j, {is_bidirectional: true, ...}]     # i, j index into vertices

Mapping to our format:

* vertex k -> node; the id is taken from the vertex name when it is ``stage_<int>`` or an
  integer string, else ``k + 1``; the name is kept.
* lanes -> undirected edges (a pair of opposite one-way lanes becomes one edge).
* vulnerable edges: a lane parameter ``stage_passable_prob: <p>``.
* scenario: RMF has none, so the importer needs one (``--scenario FILE`` with a ``scenario:``
  block, or robots at the first vertex with a uniform target prior) — stated in the summary.

Export writes one level with every edge as a bidirectional lane and our ids as
``stage_<id>`` names, plus ``stage_passable_prob`` on vulnerable lanes, so the round trip
map -> RMF -> map is lossless for the graph (the scenario is carried in a ``stage_scenario``
top-level key that RMF tools ignore).
"""
from __future__ import annotations

import re
from typing import Any, Dict, Optional

import yaml

from .loader import MapError, map_from_dict, map_to_dict
from .map_model import FORMAT_NAME, FORMAT_VERSION, TopoMap, edge_key

_ID_NAME = re.compile(r'^(?:stage_)?(-?\d+)$')


def to_rmf(topo: TopoMap, level: str = 'L1') -> Dict[str, Any]:
    idx = {n.id: k for k, n in enumerate(topo.nodes)}
    vertices = []
    for n in topo.nodes:
        params: Dict[str, Any] = {'name': f'stage_{n.id}'}
        if n.name:
            params['stage_label'] = n.name
        vertices.append([float(n.x), float(n.y), params])
    lanes = []
    for a, b in topo.edges:
        params = {'is_bidirectional': True}
        p = topo.vulnerable.get(edge_key(a, b))
        if p is not None:
            params['stage_passable_prob'] = float(p)
        lanes.append([idx[a], idx[b], params])
    doc = map_to_dict(topo)
    return {
        'building_name': topo.name,
        'levels': {level: {'vertices': vertices, 'lanes': lanes}},
        'stage_scenario': doc['scenario'],
        'stage_frame_id': topo.frame_id,
        'stage_arrival_radius': topo.arrival_radius,
    }


def from_rmf(data: Any, source: str = '<rmf>', level: Optional[str] = None,
             scenario: Optional[Dict[str, Any]] = None) -> TopoMap:
    """Build a validated TopoMap from a parsed RMF nav-graph document. Raises MapError."""
    if not isinstance(data, dict) or not isinstance(data.get('levels'), dict) or not data['levels']:
        raise MapError(source, 'levels', 'not an RMF nav graph (needs a non-empty levels mapping)')
    levels = data['levels']
    if level is None:
        if len(levels) != 1:
            raise MapError(source, 'levels', f'several levels ({", ".join(map(str, levels))}): choose one with --level')
        level = next(iter(levels))
    if level not in levels:
        raise MapError(source, f'levels.{level}', 'no such level')
    lv = levels[level] or {}
    verts, lanes = lv.get('vertices'), lv.get('lanes')
    if not isinstance(verts, list) or not isinstance(lanes, list):
        raise MapError(source, f'levels.{level}', 'needs vertices and lanes lists')
    nodes, ids = [], []
    for k, v in enumerate(verts):
        if not isinstance(v, list) or len(v) < 2:
            raise MapError(source, f'levels.{level}.vertices[{k}]', 'must be [x, y, {params}]')
        params = v[2] if len(v) > 2 and isinstance(v[2], dict) else {}
        name = str(params.get('name', '') or '')
        m = _ID_NAME.match(name)
        nid = int(m.group(1)) if m else k + 1
        node = {'id': nid, 'x': v[0], 'y': v[1]}
        label = params.get('stage_label') or ('' if m else name)
        if label:
            node['name'] = str(label)
        nodes.append(node)
        ids.append(nid)
    edges, vulnerable, seen = [], [], set()
    for k, lane in enumerate(lanes):
        if not isinstance(lane, list) or len(lane) < 2 or not all(isinstance(i, int) for i in lane[:2]):
            raise MapError(source, f'levels.{level}.lanes[{k}]', 'must be [i, j, {params}]')
        i, j = lane[0], lane[1]
        if not (0 <= i < len(ids) and 0 <= j < len(ids)):
            raise MapError(source, f'levels.{level}.lanes[{k}]', f'vertex index out of range ({i}, {j})')
        a, b = ids[i], ids[j]
        key = edge_key(a, b)
        if key in seen:  # opposite one-way lanes collapse into one undirected edge
            continue
        seen.add(key)
        edges.append([a, b])
        params = lane[2] if len(lane) > 2 and isinstance(lane[2], dict) else {}
        if 'stage_passable_prob' in params:
            vulnerable.append({'edge': [a, b], 'p': params['stage_passable_prob']})
    sc = scenario or data.get('stage_scenario') or {
        'robots': [{'name': 'robot1', 'start': ids[0]}],
        'target_prior': {nid: 1.0 / len(ids) for nid in ids},
        'target_motion': {'model': 'stationary'},
        'horizon': 30,
    }
    doc = {
        'format': FORMAT_NAME, 'version': FORMAT_VERSION,
        'name': str(data.get('building_name', 'rmf_map')),
        'frame_id': str(data.get('stage_frame_id', 'map')),
        'arrival_radius': data.get('stage_arrival_radius', 0.3),
        'nodes': nodes, 'edges': edges, 'vulnerable_edges': vulnerable, 'scenario': sc,
    }
    return map_from_dict(doc, source)


def load_rmf(path: str, level: Optional[str] = None, scenario_path: Optional[str] = None) -> TopoMap:
    try:
        with open(path, encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except OSError as e:
        raise MapError(path, 'file', f'cannot read: {e}') from None
    except yaml.YAMLError as e:
        raise MapError(path, 'document', f'not valid YAML ({getattr(e, "problem", None) or e})') from None
    scenario = None
    if scenario_path:
        try:
            with open(scenario_path, encoding='utf-8') as f:
                sdoc = yaml.safe_load(f)
        except (OSError, yaml.YAMLError) as e:
            raise MapError(scenario_path, 'file', f'cannot read scenario: {e}') from None
        if not isinstance(sdoc, dict) or not isinstance(sdoc.get('scenario'), dict):
            raise MapError(scenario_path, 'scenario', "missing required field 'scenario'")
        scenario = sdoc['scenario']
    return from_rmf(data, path, level, scenario)
