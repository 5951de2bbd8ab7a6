"""What the map server draws: a pure view of the team state and the RViz marker content it implies.

No ROS import: :func:`build_markers` returns plain dicts; ``map_server_node`` turns each into a
``visualization_msgs/Marker``. Marker dict keys::

    ns, id        str, int            -- namespace + id (stable across updates)
    type          'SPHERE_LIST' | 'LINE_LIST' | 'SPHERE' | 'CYLINDER' | 'ARROW' | 'CUBE' | 'TEXT_VIEW_FACING'
    action        'ADD' | 'DELETE'
    pose          (x, y, z)           -- position (identity orientation)
    scale         (sx, sy, sz)
    color         (r, g, b, a)        -- floats in [0, 1]
    points        [(x, y, z), ...]    -- LIST / ARROW types
    colors        [(r, g, b, a), ...] -- per point (same length as points) or absent
    text          str                 -- TEXT_VIEW_FACING only

Namespaces: ``nodes`` (one SPHERE_LIST, coloured by the target belief, default = map prior),
``node_ids`` (one text per node, id = dense index), ``edges`` (one LINE_LIST of non-vulnerable
edges; red segment if a watchdog reported one blocked), ``vulnerable_edges`` (one LINE_LIST per
vulnerable edge, id = its row in ``topo.edges``: unknown = grey dashes, passable = green,
blocked = red), ``robots`` / ``robot_labels`` / ``robot_goals`` (id = robot index in the map),
``target`` (a cube where a robot reported the target; DELETE while none), ``mission`` (one text
above the map: mission state and step, from MissionStatus; DELETE while none).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .map_model import TopoMap, edge_key

Color = Tuple[float, float, float, float]

UNKNOWN_GREY: Color = (0.6, 0.6, 0.6, 0.9)
PASSABLE_GREEN: Color = (0.1, 0.8, 0.2, 1.0)
BLOCKED_RED: Color = (0.9, 0.1, 0.1, 1.0)
EDGE_BLUE: Color = (0.35, 0.45, 0.6, 1.0)
NODE_EMPTY: Color = (0.85, 0.85, 0.85, 1.0)   # belief 0
NODE_FULL: Color = (1.0, 0.5, 0.0, 1.0)       # the node of highest belief
TEXT_WHITE: Color = (1.0, 1.0, 1.0, 1.0)
TARGET_MAGENTA: Color = (0.9, 0.0, 0.9, 1.0)
DEAD_GREY: Color = (0.3, 0.3, 0.3, 0.6)
ROBOT_PALETTE: Sequence[Color] = ((0.1, 0.4, 1.0, 1.0), (1.0, 0.8, 0.0, 1.0), (0.0, 0.8, 0.8, 1.0),
                                  (0.6, 0.2, 0.9, 1.0), (0.5, 0.3, 0.1, 1.0), (1.0, 0.4, 0.7, 1.0))
DASHES = 7          # dashes drawn for an unknown vulnerable edge


@dataclass
class RobotView:
    node: int           # node id
    goal: int           # node id
    mode: str = 'idle'
    alive: bool = True
    reported: bool = False   # False until the first RobotState (shown at its start node)


class MapView:
    """Team state as shown in RViz. Mutated only with already-validated messages."""

    def __init__(self, topo: TopoMap):
        self.topo = topo
        self.edge_status: Dict[Tuple[int, int], str] = {}       # sorted ids -> 'passable'|'blocked'
        self.robots: Dict[str, RobotView] = {r.name: RobotView(r.start, r.start) for r in topo.scenario.robots}
        self.target: Optional[Tuple[str, int]] = None            # (robot, node id) of a TargetFound
        self.belief: np.ndarray = topo.prior_vector()            # [n] over dense indices
        self.belief_is_prior = True
        self.mission: Optional[str] = None                       # one-line mission summary

    # -- updates (messages from stage_msgs_py.codec, already checked against the map) ---------
    def apply_edge_status(self, msg) -> None:
        self.edge_status[edge_key(*msg.edge)] = msg.status

    def apply_robot_state(self, msg) -> None:
        self.robots[msg.robot] = RobotView(msg.node, msg.goal, msg.mode, msg.alive, True)

    def apply_target_found(self, msg) -> None:
        self.target = (msg.robot, msg.node)

    def apply_mission_status(self, msg) -> None:
        self.mission = f'mission {msg.state}, step {msg.step}' + (
            f', capture time {msg.capture_time}' if msg.capture_time is not None else '')

    def set_belief(self, belief) -> None:
        """Hook for a broadcast target belief: ``[n]`` non-negative over dense indices (normalised here)."""
        b = np.asarray(belief, dtype=np.float64)
        if b.shape != (self.topo.num_nodes,) or not np.all(np.isfinite(b)) or np.any(b < 0) or b.sum() <= 0:
            raise ValueError(f'belief must be [{self.topo.num_nodes}] finite, non-negative, not all zero; '
                             f'got shape {b.shape}')
        self.belief = b / b.sum()
        self.belief_is_prior = False

    def edge_state(self, a: int, b: int) -> str:
        """'unknown' | 'passable' | 'blocked' for edge (a, b) (node ids)."""
        key = edge_key(a, b)
        if key in self.edge_status:
            return self.edge_status[key]
        return 'unknown' if key in self.topo.vulnerable else 'passable'


# --------------------------------------------------------------------------- geometry helpers
def _sizes(topo: TopoMap) -> Dict[str, float]:
    r = topo.arrival_radius
    return {'node': 1.2 * r, 'line': 0.25 * r, 'text': 0.9 * r, 'robot': 1.6 * r, 'z_text': 1.5 * r}


def _lerp(c0: Color, c1: Color, t: float) -> Color:
    return tuple(float(a + (b - a) * t) for a, b in zip(c0, c1))


def _dashes(p: np.ndarray, q: np.ndarray, n: int = DASHES) -> List[Tuple[float, float, float]]:
    """Endpoints of ``n`` dashes along p->q (LINE_LIST pairs), gaps as long as dashes."""
    pts = []
    for k in range(n):
        t0, t1 = k / n, (k + 0.5) / n
        for t in (t0, t1):
            x, y = p + (q - p) * t
            pts.append((float(x), float(y), 0.0))
    return pts


def edge_color(state: str) -> Color:
    return {'unknown': UNKNOWN_GREY, 'passable': PASSABLE_GREEN, 'blocked': BLOCKED_RED}[state]


# --------------------------------------------------------------------------- builder
def build_markers(view: MapView) -> List[dict]:
    """The full marker set for ``view`` (every marker, every time: RViz then needs no history)."""
    topo = view.topo
    pos = topo.positions()                      # [n, 2]
    size = _sizes(topo)
    out: List[dict] = []

    def xyz(node_id: int, z: float = 0.0):
        x, y = pos[topo.index(node_id)]
        return (float(x), float(y), float(z))

    # nodes coloured by belief (relative to the most likely node)
    bmax = float(view.belief.max()) if view.belief.size else 0.0
    colors = [_lerp(NODE_EMPTY, NODE_FULL, (float(b) / bmax) if bmax > 0 else 0.0) for b in view.belief]
    out.append({'ns': 'nodes', 'id': 0, 'type': 'SPHERE_LIST', 'action': 'ADD', 'pose': (0.0, 0.0, 0.0),
                'scale': (size['node'],) * 3, 'color': NODE_EMPTY,
                'points': [xyz(n.id) for n in topo.nodes], 'colors': colors})
    for i, n in enumerate(topo.nodes):
        b = float(view.belief[i])
        label = f'{n.id}' + (f' ({100 * b:.0f}%)' if b >= 0.005 else '')
        out.append({'ns': 'node_ids', 'id': i, 'type': 'TEXT_VIEW_FACING', 'action': 'ADD',
                    'pose': xyz(n.id, size['z_text']), 'scale': (0.0, 0.0, size['text']),
                    'color': TEXT_WHITE, 'text': label})

    # ordinary edges: one line list (a watchdog-blocked one turns red)
    pts, cols = [], []
    for a, b in topo.edges:
        if edge_key(a, b) in topo.vulnerable:
            continue
        c = BLOCKED_RED if view.edge_state(a, b) == 'blocked' else EDGE_BLUE
        pts += [xyz(a), xyz(b)]
        cols += [c, c]
    out.append({'ns': 'edges', 'id': 0, 'type': 'LINE_LIST', 'action': 'ADD', 'pose': (0.0, 0.0, 0.0),
                'scale': (size['line'], 0.0, 0.0), 'color': EDGE_BLUE, 'points': pts, 'colors': cols})

    # vulnerable edges: one marker each, coloured by what the team knows
    for k, (a, b) in enumerate(topo.edges):
        if edge_key(a, b) not in topo.vulnerable:
            continue
        state = view.edge_state(a, b)
        p, q = np.asarray(xyz(a)[:2]), np.asarray(xyz(b)[:2])
        points = _dashes(p, q) if state == 'unknown' else [xyz(a), xyz(b)]
        width = size['line'] * (2.0 if state == 'blocked' else 1.5)
        out.append({'ns': 'vulnerable_edges', 'id': k, 'type': 'LINE_LIST', 'action': 'ADD',
                    'pose': (0.0, 0.0, 0.0), 'scale': (width, 0.0, 0.0), 'color': edge_color(state),
                    'points': points, 'text': f'{a}-{b} {state}'})

    # robots: body at the current node, label, arrow to the goal (deleted when goal == node)
    for i, r in enumerate(topo.scenario.robots):
        rv = view.robots[r.name]
        col = ROBOT_PALETTE[i % len(ROBOT_PALETTE)] if rv.alive else DEAD_GREY
        if not rv.reported:
            col = col[:3] + (0.5,)
        out.append({'ns': 'robots', 'id': i, 'type': 'CYLINDER', 'action': 'ADD',
                    'pose': xyz(rv.node, 0.5 * size['robot']),
                    'scale': (size['robot'], size['robot'], size['robot']), 'color': col})
        out.append({'ns': 'robot_labels', 'id': i, 'type': 'TEXT_VIEW_FACING', 'action': 'ADD',
                    'pose': xyz(rv.node, size['robot'] + size['z_text']), 'scale': (0.0, 0.0, size['text']),
                    'color': col, 'text': f'{r.name} [{rv.mode}]'})
        arrow = {'ns': 'robot_goals', 'id': i, 'type': 'ARROW', 'pose': (0.0, 0.0, 0.0),
                 'scale': (size['line'] * 1.5, size['line'] * 3.0, size['line'] * 3.0), 'color': col}
        if rv.goal != rv.node:
            arrow.update(action='ADD', points=[xyz(rv.node, 0.1), xyz(rv.goal, 0.1)])
        else:
            arrow.update(action='DELETE')
        out.append(arrow)

    target = {'ns': 'target', 'id': 0, 'type': 'CUBE', 'scale': (size['robot'],) * 3, 'color': TARGET_MAGENTA}
    if view.target is not None:
        target.update(action='ADD', pose=xyz(view.target[1], 0.5 * size['robot']), text=f'found by {view.target[0]}')
    else:
        target.update(action='DELETE', pose=(0.0, 0.0, 0.0))
    out.append(target)

    x0, y1 = pos[:, 0].min(), pos[:, 1].max()
    mission = {'ns': 'mission', 'id': 0, 'type': 'TEXT_VIEW_FACING', 'scale': (0.0, 0.0, 1.5 * size['text']),
               'color': TEXT_WHITE, 'pose': (float(x0), float(y1 + 4 * size['text']), size['z_text'])}
    if view.mission is not None:
        mission.update(action='ADD', text=view.mission)
    else:
        mission.update(action='DELETE')
    out.append(mission)
    return out


def find_marker(markers: List[dict], ns: str, marker_id: int) -> Optional[dict]:
    for m in markers:
        if m['ns'] == ns and m['id'] == marker_id:
            return m
    return None


def vulnerable_edge_marker_id(topo: TopoMap, a: int, b: int) -> int:
    """The ``vulnerable_edges`` marker id of edge (a, b): its row in ``topo.edges``."""
    key = edge_key(a, b)
    for k, e in enumerate(topo.edges):
        if edge_key(*e) == key:
            return k
    raise KeyError(f'edge [{a}, {b}] is not in map {topo.name!r}')
