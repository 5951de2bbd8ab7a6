"""Load, validate and serialise STAGE topological maps (YAML format ``stage_topo_map`` v1).

Every problem raises :class:`MapError`, whose ``str`` is one line: ``FILE: ENTRY: what is wrong``.
Scenario overrides (one passability for every vulnerable edge, team size, horizon) live here so
that every tool applies them the same way (:func:`add_override_args`, :func:`apply_overrides`).

Format (all lengths in metres)::

    format: stage_topo_map
    version: 1
    name: simple_case
    frame_id: map
    arrival_radius: 0.3          # optional, default 0.3; nodes must be > 2 * radius apart
    nodes:                       # id: int, x/y: float, name: optional str
      - {id: 1, x: 0.0, y: 2.0, name: hall}
    edges:                       # undirected, each once
      - [1, 3]
    vulnerable_edges:            # optional; each must also be in edges
      - {edge: [3, 16], p: 0.5}  # prior probability that the edge is passable
    scenario:
      robots:
        - {name: robot1, start: 1}
      target_prior: {7: 0.6, 17: 0.4}   # node id -> probability, sums to 1
      target_motion: {model: stationary}  # | {model: random_walk} | {model: matrix, matrix: [[...]]}
      horizon: 20                # T, moves per episode
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
from dataclasses import dataclass
from importlib import resources
from typing import Any, Dict, List, Optional

import yaml
from stage_msgs_py.codec import MAX_NAME_CHARS, MAX_ROBOTS   # every robot name travels in messages

from .map_model import (FORMAT_NAME, FORMAT_VERSION, MOTION_MATRIX, MOTION_MODELS, Node, Robot,
                        Scenario, TargetMotion, TopoMap, edge_key, map_to_dict)   # map_to_dict: re-exported
from .share import share_path

DEFAULT_ARRIVAL_RADIUS = 0.3
PROB_TOL = 1e-6
GRAPH_EXTENSIONS = ('.json', '.graphml')   # formats ``topo-map import`` reads
_ROBOT_NAME = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')  # must be a valid ROS namespace segment


class MapError(ValueError):
    """A map (or scenario override) is invalid. ``str(err)`` is a single line."""

    def __init__(self, source: str, entry: str, message: str):
        self.source, self.entry, self.message = source or '<map>', entry, message
        super().__init__(f'{self.source}: {entry}: {message}')


# --------------------------------------------------------------------------- shipped maps
def maps_dir() -> str:
    """The shipped maps: ``share/topo_map/maps`` when installed through ament (colcon), else the
    package's own ``maps/`` (the source tree in an editable install)."""
    return share_path('topo_map', 'maps') or str(resources.files('topo_map') / 'maps')


def shipped_map_names() -> List[str]:
    root = maps_dir()
    return sorted(f[:-5] for f in os.listdir(root) if f.endswith('.yaml'))


def resolve_map_path(name_or_path: str) -> str:
    """A path to an existing file, or the name of a shipped map (``lab_demo``, ``office.yaml`` …),
    looked up in :func:`maps_dir` whatever the working directory."""
    if os.path.isfile(name_or_path):
        return name_or_path
    name = name_or_path[:-5] if name_or_path.endswith('.yaml') else name_or_path
    candidate = os.path.join(maps_dir(), f'{name}.yaml')
    if name and os.path.sep not in name and os.path.isfile(candidate):
        return candidate
    raise MapError(name_or_path, 'file',
                   f'no such file, and not a shipped map (shipped in {maps_dir()}: {", ".join(shipped_map_names())})')


def load_map(name_or_path: str, overrides: Optional['ScenarioOverrides'] = None) -> TopoMap:
    """Read, validate and (optionally) override a map. Raises :class:`MapError`."""
    path = resolve_map_path(name_or_path)
    try:
        with open(path, 'r', encoding='utf-8') as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise MapError(path, 'file', f'cannot read: {e}') from None
    try:
        topo = parse_map(text, source=path)
    except MapError as e:
        ext = os.path.splitext(path)[1].lower()
        if ext in GRAPH_EXTENSIONS and not re.search(rf'\bformat"?\s*:\s*"?{FORMAT_NAME}\b', text):
            raise MapError(e.source, e.entry, f'{e.message} (a graph file, not a STAGE map? convert it with '
                                              f'`topo-map import {path} --out MAP.yaml`)') from None
        raise
    return apply_overrides(topo, overrides) if overrides else topo


def parse_map(text: str, source: str = '<map>') -> TopoMap:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, 'problem_mark', None)
        where = f'line {mark.line + 1}' if mark is not None else 'document'
        raise MapError(source, where, f'not valid YAML ({getattr(e, "problem", None) or e})') from None
    return map_from_dict(data, source)


# --------------------------------------------------------------------------- validation
def _req(d: Dict[str, Any], key: str, where: str, source: str):
    if key not in d:
        raise MapError(source, where or 'map', f"missing required field '{key}'")
    return d[key]


def _typed(value, types, entry: str, what: str, source: str):
    # bool is an int subclass: never accept it where a number is wanted
    if isinstance(value, bool) or not isinstance(value, types):
        raise MapError(source, entry, f'must be {what}, got {type(value).__name__} {value!r}')
    return value


def _number(value, entry, source) -> float:
    v = float(_typed(value, (int, float), entry, 'a number', source))
    if not math.isfinite(v):
        raise MapError(source, entry, f'must be finite, got {value!r}')
    return v


def _prob(value, entry, source) -> float:
    v = _number(value, entry, source)
    if not 0.0 <= v <= 1.0:
        raise MapError(source, entry, f'probability must be in [0, 1], got {v}')
    return v


def map_from_dict(data: Any, source: str = '<map>') -> TopoMap:
    """Validate a parsed YAML document and build a :class:`TopoMap`."""
    if not isinstance(data, dict):
        raise MapError(source, 'document', f'top level must be a mapping, got {type(data).__name__}')
    fmt = _req(data, 'format', '', source)
    if fmt != FORMAT_NAME:
        raise MapError(source, 'format', f"must be '{FORMAT_NAME}', got {fmt!r}")
    version = _req(data, 'version', '', source)
    if version != FORMAT_VERSION:
        raise MapError(source, 'version', f'unsupported version {version!r} (this loader reads {FORMAT_VERSION})')
    name = _typed(_req(data, 'name', '', source), str, 'name', 'a string', source)
    frame_id = _typed(_req(data, 'frame_id', '', source), str, 'frame_id', 'a string', source)
    radius = _number(data.get('arrival_radius', DEFAULT_ARRIVAL_RADIUS), 'arrival_radius', source)
    if radius <= 0:
        raise MapError(source, 'arrival_radius', f'must be > 0, got {radius}')

    # nodes
    raw_nodes = _typed(_req(data, 'nodes', '', source), list, 'nodes', 'a list', source)
    if not raw_nodes:
        raise MapError(source, 'nodes', 'must list at least one node')
    nodes: List[Node] = []
    seen = set()
    for k, rn in enumerate(raw_nodes):
        entry = f'nodes[{k}]'
        _typed(rn, dict, entry, 'a mapping with id, x, y', source)
        nid = _typed(_req(rn, 'id', entry, source), int, f'{entry}.id', 'an integer', source)
        entry = f'node {nid}'
        if nid in seen:
            raise MapError(source, entry, 'duplicate node id')
        seen.add(nid)
        x = _number(_req(rn, 'x', entry, source), f'{entry}.x', source)
        y = _number(_req(rn, 'y', entry, source), f'{entry}.y', source)
        nname = _typed(rn.get('name', ''), str, f'{entry}.name', 'a string', source)
        nodes.append(Node(nid, x, y, nname))

    # edges
    raw_edges = _typed(_req(data, 'edges', '', source), list, 'edges', 'a list', source)
    edges = []
    seen_e = set()
    for k, re_ in enumerate(raw_edges):
        e = _edge(re_, f'edges[{k}]', seen, source)
        if edge_key(*e) in seen_e:
            raise MapError(source, f'edge {list(e)}', 'duplicate edge')
        seen_e.add(edge_key(*e))
        edges.append(e)

    # vulnerable edges
    raw_v = _typed(data.get('vulnerable_edges', []) or [], list, 'vulnerable_edges', 'a list', source)
    vulnerable: Dict[tuple, float] = {}
    for k, rv in enumerate(raw_v):
        entry = f'vulnerable_edges[{k}]'
        _typed(rv, dict, entry, 'a mapping with edge and p', source)
        e = _edge(_req(rv, 'edge', entry, source), f'{entry}.edge', seen, source)
        key = edge_key(*e)
        entry = f'vulnerable edge {list(e)}'
        if key not in seen_e:
            raise MapError(source, entry, 'is not in edges')
        if key in vulnerable:
            raise MapError(source, entry, 'listed twice')
        vulnerable[key] = _prob(_req(rv, 'p', entry, source), f'{entry}.p', source)

    scenario = _scenario(_req(data, 'scenario', '', source), seen, len(nodes), source)
    topo = TopoMap(name=name, frame_id=frame_id, arrival_radius=radius, nodes=tuple(nodes),
                   edges=tuple(edges), vulnerable=vulnerable, scenario=scenario, source=source)
    _check_geometry(topo)
    _check_connected(topo)
    return topo


def _edge(raw, entry, node_ids, source):
    if (not isinstance(raw, (list, tuple)) or len(raw) != 2
            or any(isinstance(v, bool) or not isinstance(v, int) for v in raw)):
        raise MapError(source, entry, f'must be a pair of node ids [a, b], got {raw!r}')
    a, b = raw
    for v in (a, b):
        if v not in node_ids:
            raise MapError(source, f'edge {[a, b]}', f'unknown node {v}')
    if a == b:
        raise MapError(source, f'edge {[a, b]}', 'self-loop')
    return (a, b)


def _scenario(raw, node_ids, n, source) -> Scenario:
    _typed(raw, dict, 'scenario', 'a mapping', source)
    raw_robots = _typed(_req(raw, 'robots', 'scenario', source), list, 'scenario.robots', 'a list', source)
    if not raw_robots:
        raise MapError(source, 'scenario.robots', 'must list at least one robot')
    if len(raw_robots) > MAX_ROBOTS:
        raise MapError(source, 'scenario.robots', f'at most {MAX_ROBOTS} robots, got {len(raw_robots)}')
    robots, names = [], set()
    for k, rr in enumerate(raw_robots):
        entry = f'scenario.robots[{k}]'
        _typed(rr, dict, entry, 'a mapping with name and start', source)
        rname = _typed(_req(rr, 'name', entry, source), str, f'{entry}.name', 'a string', source)
        if not _ROBOT_NAME.match(rname):
            raise MapError(source, f'robot {rname!r}', 'name must match [A-Za-z][A-Za-z0-9_]* (a ROS namespace)')
        if len(rname) > MAX_NAME_CHARS:
            raise MapError(source, f'robot {rname[:20]}...', f'name is longer than {MAX_NAME_CHARS} characters')
        if rname in names:
            raise MapError(source, f'robot {rname}', 'duplicate robot name')
        names.add(rname)
        start = _typed(_req(rr, 'start', entry, source), int, f'robot {rname}.start', 'a node id', source)
        if start not in node_ids:
            raise MapError(source, f'robot {rname}.start', f'unknown node {start}')
        robots.append(Robot(rname, start))

    raw_prior = _typed(_req(raw, 'target_prior', 'scenario', source), dict, 'scenario.target_prior',
                       'a mapping node id -> probability', source)
    prior = {}
    for nid, p in raw_prior.items():
        entry = f'scenario.target_prior[{nid}]'
        if isinstance(nid, bool) or not isinstance(nid, int) or nid not in node_ids:
            raise MapError(source, entry, f'unknown node {nid!r}')
        prior[nid] = _prob(p, entry, source)
    total = sum(prior.values())
    if abs(total - 1.0) > PROB_TOL:
        raise MapError(source, 'scenario.target_prior', f'must sum to 1, sums to {total:.6g}')

    raw_m = raw.get('target_motion', {'model': 'stationary'})
    _typed(raw_m, dict, 'scenario.target_motion', 'a mapping with model', source)
    model = _req(raw_m, 'model', 'scenario.target_motion', source)
    if model not in MOTION_MODELS:
        raise MapError(source, 'scenario.target_motion.model', f'unknown model {model!r} (one of {", ".join(MOTION_MODELS)})')
    matrix = None
    if model == MOTION_MATRIX:
        m = _req(raw_m, 'matrix', 'scenario.target_motion', source)
        if not isinstance(m, list) or len(m) != n or any(not isinstance(r, list) or len(r) != n for r in m):
            raise MapError(source, 'scenario.target_motion.matrix', f'must be a {n}x{n} list of rows (node file order)')
        rows = []
        for i, r in enumerate(m):
            row = tuple(_prob(v, f'scenario.target_motion.matrix[{i}]', source) for v in r)
            if abs(sum(row) - 1.0) > PROB_TOL:
                raise MapError(source, f'scenario.target_motion.matrix[{i}]', f'row must sum to 1, sums to {sum(row):.6g}')
            rows.append(row)
        matrix = tuple(rows)
    horizon = _typed(raw.get('horizon', 30), int, 'scenario.horizon', 'an integer', source)
    if horizon < 1:
        raise MapError(source, 'scenario.horizon', f'must be >= 1, got {horizon}')
    return Scenario(tuple(robots), prior, TargetMotion(model, matrix), horizon)


def _check_geometry(topo: TopoMap):
    import numpy as np
    pos = topo.positions()
    if len(pos) < 2:
        return
    d = np.sqrt(((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    i, j = np.unravel_index(np.argmin(d), d.shape)
    if d[i, j] <= 2 * topo.arrival_radius:
        a, b = topo.nodes[min(i, j)].id, topo.nodes[max(i, j)].id
        raise MapError(topo.source, f'nodes {a} and {b}',
                       f'{d[i, j]:.3g} m apart, not more than twice the arrival radius '
                       f'({topo.arrival_radius} m): arrival would be ambiguous')


def _components(nodes, edges) -> List[List]:
    """Connected components (each sorted) of the undirected graph, in order of their first node."""
    nbrs: Dict[Any, list] = {v: [] for v in nodes}
    for a, b in edges:
        nbrs[a].append(b)
        nbrs[b].append(a)
    seen, comps = set(), []
    for v in nodes:
        if v in seen:
            continue
        seen.add(v)
        comp, stack = [v], [v]
        while stack:
            for w in nbrs[stack.pop()]:
                if w not in seen:
                    seen.add(w)
                    comp.append(w)
                    stack.append(w)
        comps.append(sorted(comp))
    return comps


def _check_connected(topo: TopoMap):
    # a plain search: importing networkx here would cost every map load (and stage-eval) ~0.2 s
    comps = _components(topo.node_ids, [e for e in topo.edges if edge_key(*e) not in topo.vulnerable])
    if len(comps) > 1:
        comps = sorted(comps, key=len)
        raise MapError(topo.source, 'graph',
                       f'disconnected when every vulnerable edge is blocked (isolated: nodes {comps[0]})')


# --------------------------------------------------------------------------- serialisation
# (the canonical document, map_to_dict, is in map_model: TopoMap.content_hash hashes it)
class _FlowListDumper(yaml.SafeDumper):
    pass


def _flow_short_lists(dumper, data):
    flow = len(data) <= 3 and all(isinstance(v, (int, float)) for v in data)
    return dumper.represent_sequence('tag:yaml.org,2002:seq', data, flow_style=flow)


def _flow_small_dicts(dumper, data):
    flow = len(data) <= 4 and all(isinstance(v, (int, float, str)) for v in data.values())
    return dumper.represent_mapping('tag:yaml.org,2002:map', data.items(), flow_style=flow)


_FlowListDumper.add_representer(list, _flow_short_lists)
_FlowListDumper.add_representer(dict, _flow_small_dicts)


def dump_map(topo: TopoMap, header: str = '') -> str:
    body = yaml.dump(map_to_dict(topo), Dumper=_FlowListDumper, sort_keys=False, width=120)
    return (header + body) if header else body


# --------------------------------------------------------------------------- overrides
@dataclass(frozen=True)
class ScenarioOverrides:
    """Command-line changes to a map's scenario, applied identically by every tool."""

    passable_prob: Optional[float] = None  # one prior passability for every vulnerable edge
    num_robots: Optional[int] = None       # team size; extra robots start where the last listed one does
    horizon: Optional[int] = None          # T

    def any(self) -> bool:
        return any(v is not None for v in dataclasses.astuple(self))


def add_override_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group('scenario overrides')
    g.add_argument('--passable-prob', type=float, default=None, metavar='P',
                   help='prior passability for every vulnerable edge (default: as in the map)')
    g.add_argument('--num-robots', type=int, default=None, metavar='N',
                   help='team size (default: as in the map)')
    g.add_argument('--horizon', type=int, default=None, metavar='T',
                   help='episode horizon in moves (default: as in the map)')


def overrides_from_args(args: argparse.Namespace) -> ScenarioOverrides:
    return ScenarioOverrides(getattr(args, 'passable_prob', None), getattr(args, 'num_robots', None),
                             getattr(args, 'horizon', None))


def override_flags(ov: ScenarioOverrides) -> List[str]:
    """The command-line flags of :func:`add_override_args` that give ``ov`` (none for an unset field):
    a tool that starts another passes its overrides on with these."""
    return [a for k, v in dataclasses.asdict(ov).items() if v is not None
            for a in (f'--{k.replace("_", "-")}', str(v))]


# ROS parameters cannot be unset: a node spells "as in the map" passable_prob < 0, num_robots 0, horizon 0
UNSET_PARAMS = {'passable_prob': -1.0, 'num_robots': 0, 'horizon': 0}


def override_params(ov: ScenarioOverrides) -> Dict[str, Any]:
    """The node parameters ``passable_prob``, ``num_robots``, ``horizon`` that carry ``ov``."""
    return {k: (UNSET_PARAMS[k] if v is None else v) for k, v in dataclasses.asdict(ov).items()}


def overrides_from_params(passable_prob: float = -1.0, num_robots: int = 0, horizon: int = 0) -> ScenarioOverrides:
    """Inverse of :func:`override_params` (a node's parameters -> the overrides)."""
    return ScenarioOverrides(None if passable_prob < 0 else float(passable_prob), num_robots or None, horizon or None)


def apply_overrides(topo: TopoMap, ov: ScenarioOverrides) -> TopoMap:
    """A new map with the overrides applied (the input is not modified). Raises MapError."""
    src = topo.source
    vulnerable = dict(topo.vulnerable)
    scenario = topo.scenario
    if ov.passable_prob is not None:
        p = ov.passable_prob
        if not (isinstance(p, (int, float)) and 0.0 <= p <= 1.0):
            raise MapError(src, '--passable-prob', f'must be in [0, 1], got {p}')
        vulnerable = {e: float(p) for e in vulnerable}
    if ov.num_robots is not None:
        n = ov.num_robots
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise MapError(src, '--num-robots', f'must be an integer >= 1, got {n}')
        if n > MAX_ROBOTS:
            raise MapError(src, '--num-robots', f'at most {MAX_ROBOTS} robots, got {n}')
        robots = list(scenario.robots[:n])
        names = {r.name for r in robots}
        k = 1
        while len(robots) < n:
            name = f'robot{k}'
            if name not in names:
                robots.append(Robot(name, scenario.robots[-1].start))
                names.add(name)
            k += 1
        scenario = dataclasses.replace(scenario, robots=tuple(robots))
    if ov.horizon is not None:
        if isinstance(ov.horizon, bool) or not isinstance(ov.horizon, int) or ov.horizon < 1:
            raise MapError(src, '--horizon', f'must be an integer >= 1, got {ov.horizon}')
        scenario = dataclasses.replace(scenario, horizon=ov.horizon)
    return dataclasses.replace(topo, vulnerable=vulnerable, scenario=scenario, _index={})
