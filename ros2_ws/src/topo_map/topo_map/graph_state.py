"""What the team knows about the topology: edge statuses, the revealed graph G_t and its distances.

All indices are dense node indices (see :mod:`topo_map.map_model`).

* Status of each edge: ``UNKNOWN`` (vulnerable, not yet seen), ``PASSABLE`` or ``BLOCKED``.
  Non-vulnerable edges start ``PASSABLE``; a navigation watchdog may still report one ``BLOCKED``.
* Reveal rule: a vulnerable edge's status becomes known when a robot is at one of its endpoints.
* G_t = non-vulnerable edges + vulnerable edges confirmed passable (unknown and blocked edges are
  not traversable).
* Distances: all-pairs hop counts on G_t (``inf`` when unreachable), updated incrementally when an
  edge is added (O(n^2)) and recomputed by BFS when one is removed.
* Distance-drop sets (STAGE Eq. 5): for a newly confirmed edge (v_p, v_q), the nodes v with
  ``d_{t-1}(v, v_p) - d_t(v, v_p) > delta`` (likewise for v_q).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from .map_model import TopoMap


class EdgeStatus(enum.IntEnum):
    UNKNOWN = 0
    PASSABLE = 1
    BLOCKED = 2


@dataclass(frozen=True)
class Reveal:
    """One status change: edge row ``edge`` (index into ``GraphState.pairs``) became ``status``."""

    edge: int
    status: EdgeStatus


def all_pairs_hops(n: int, pairs: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """``[n, n]`` float hop distances over the usable edges (BFS from every node; inf if unreachable)."""
    adj: List[List[int]] = [[] for _ in range(n)]
    for (a, b), ok in zip(pairs, usable):
        if ok:
            adj[a].append(b)
            adj[b].append(a)
    dist = np.full((n, n), np.inf)
    for s in range(n):
        row = dist[s]
        row[s] = 0.0
        frontier, d = [s], 0
        while frontier:
            d += 1
            nxt = []
            for u in frontier:
                for v in adj[u]:
                    if row[v] == np.inf:
                        row[v] = d
                        nxt.append(v)
            frontier = nxt
    return dist


class GraphState:
    """Edge knowledge of the team plus distances on the revealed graph.

    Attributes:
        pairs: ``[E, 2]`` dense endpoints per edge (``i < j``), the map's edge order.
        vulnerable: ``[E]`` bool.
        prior: ``[E]`` prior passability (1 for non-vulnerable edges).
        status: ``[E]`` int8 :class:`EdgeStatus`.
        dist: ``[n, n]`` hop distances on G_t.
    """

    def __init__(self, topo: TopoMap):
        self.n = topo.num_nodes
        self.pairs = topo.edge_index_pairs()
        self.vulnerable = topo.vulnerable_mask()
        self.prior = topo.vulnerable_prior()
        self.status = np.where(self.vulnerable, EdgeStatus.UNKNOWN, EdgeStatus.PASSABLE).astype(np.int8)
        self._edge_of: Dict[Tuple[int, int], int] = {}
        for k, (a, b) in enumerate(self.pairs):
            self._edge_of[(int(a), int(b))] = k
            self._edge_of[(int(b), int(a))] = k
        self.incident: List[List[int]] = [[] for _ in range(self.n)]
        for k, (a, b) in enumerate(self.pairs):
            self.incident[a].append(k)
            self.incident[b].append(k)
        self.dist = all_pairs_hops(self.n, self.pairs, self.usable())

    # ---------------------------------------------------------------- queries
    def edge_id(self, a: int, b: int) -> Optional[int]:
        """Row of the edge between dense nodes a and b, or None if the map has no such edge."""
        return self._edge_of.get((a, b))

    def usable(self) -> np.ndarray:
        """``[E]`` bool: edges of G_t (known passable)."""
        return self.status == EdgeStatus.PASSABLE

    def neighbours(self, v: int) -> List[int]:
        """Nodes reachable from v in one move over a known-passable edge, ascending."""
        out = [int(self.pairs[k][0] + self.pairs[k][1] - v) for k in self.incident[v]
               if self.status[k] == EdgeStatus.PASSABLE]
        return sorted(out)

    def unknown_at(self, v: int) -> List[int]:
        """Edge rows incident to v whose status is still unknown."""
        return [k for k in self.incident[v] if self.status[k] == EdgeStatus.UNKNOWN]

    def copy(self) -> 'GraphState':
        other = object.__new__(GraphState)
        other.__dict__.update(self.__dict__)
        other.status = self.status.copy()
        other.dist = self.dist.copy()
        return other

    # ---------------------------------------------------------------- updates
    def set_status(self, edge: int, status: EdgeStatus) -> Optional[Reveal]:
        """Record an edge status; returns the Reveal if anything changed.

        A status that is already known is not overwritten (first report wins; a conflicting
        report returns None and the caller decides how to warn). The exception is the watchdog
        case: a known-PASSABLE edge may be downgraded to BLOCKED.
        """
        status = EdgeStatus(status)
        old = EdgeStatus(int(self.status[edge]))
        if old == status or status == EdgeStatus.UNKNOWN:
            return None
        if old == EdgeStatus.BLOCKED:
            return None
        self.status[edge] = status
        a, b = int(self.pairs[edge][0]), int(self.pairs[edge][1])
        if status == EdgeStatus.PASSABLE:
            self._add_edge(a, b)
        elif old == EdgeStatus.PASSABLE:  # passable -> blocked: an edge left G_t
            self.dist = all_pairs_hops(self.n, self.pairs, self.usable())
        return Reveal(edge, status)

    def reveal_at(self, nodes: Iterable[int], truth: Sequence[bool]) -> List[Reveal]:
        """Apply the reveal rule: every unknown edge incident to a node in ``nodes`` takes its
        true status from ``truth`` (``[E]`` bool passable). Returns the changes, in edge order."""
        edges = sorted({k for v in nodes for k in self.unknown_at(int(v))})
        out = []
        for k in edges:
            r = self.set_status(k, EdgeStatus.PASSABLE if truth[k] else EdgeStatus.BLOCKED)
            if r is not None:
                out.append(r)
        return out

    def _add_edge(self, a: int, b: int) -> None:
        d = self.dist
        # A unit edge (a, b) can only shorten paths that use it once: x -> a - b -> y or x -> b - a -> y.
        via = np.minimum(d[:, [a]] + 1.0 + d[[b], :], d[:, [b]] + 1.0 + d[[a], :])
        np.minimum(d, via, out=d)


def distance_drop_sets(dist_before: np.ndarray, dist_after: np.ndarray, p: int, q: int,
                       delta: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """STAGE Eq. 5 for a newly confirmed edge (p, q).

    Returns ``(V_p, V_q)``: sorted dense node indices v with
    ``d_before(v, p) - d_after(v, p) > delta`` (resp. q). A node that becomes reachable counts as an
    infinite drop; a node still unreachable does not count.
    """
    def drop(src: int) -> np.ndarray:
        before, after = dist_before[:, src], dist_after[:, src]
        with np.errstate(invalid='ignore'):
            dlt = np.where(np.isinf(before) & np.isfinite(after), np.inf, before - after)
        return np.flatnonzero(np.nan_to_num(dlt, nan=-np.inf) > delta)
    return drop(p), drop(q)
