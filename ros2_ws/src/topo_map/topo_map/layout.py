"""Deterministic metric layout for graphs that come without coordinates (OFFICE, MUSEUM).

Run once by ``scripts/convert_reference_maps.py``; the result is stored in the map file, so a
networkx upgrade can never move a shipped map.
"""
from __future__ import annotations

from typing import Dict, Iterable, Tuple

import networkx as nx
import numpy as np


def metric_layout(node_ids: Iterable[int], edges: Iterable[Tuple[int, int]],
                  min_separation: float = 1.5, seed: int = 0) -> Dict[int, Tuple[float, float]]:
    """Spring layout (fixed seed) scaled so the closest two nodes are ``min_separation`` metres
    apart (plus a 5% margin), rounded to centimetres, with the bounding box at the origin."""
    g = nx.Graph()
    ids = list(node_ids)
    g.add_nodes_from(ids)
    g.add_edges_from(edges)
    pos = nx.spring_layout(g, seed=seed, iterations=1000)
    xy = np.array([pos[v] for v in ids], dtype=np.float64)
    d = np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    xy *= 1.05 * min_separation / d.min()
    xy -= xy.min(axis=0)
    xy = np.round(xy, 2)
    return {v: (float(x), float(y)) for v, (x, y) in zip(ids, xy)}
