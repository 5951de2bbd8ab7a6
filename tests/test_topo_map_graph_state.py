"""Graph state: reveal rule, incremental distances vs full BFS, Eq. 5 distance-drop sets."""
import numpy as np
import pytest

from topo_map.graph_state import EdgeStatus, GraphState, all_pairs_hops, distance_drop_sets
from topo_map.loader import load_map, map_from_dict


def random_map(rng, n=25, extra=20, n_vuln=8):
    """A random connected map: a random spanning tree plus extra edges, some of them vulnerable."""
    nodes = [{'id': i + 1, 'x': float(i % 5) * 2.0, 'y': float(i // 5) * 2.0} for i in range(n)]
    edges = set()
    for v in range(1, n):
        edges.add(tuple(sorted((v + 1, int(rng.integers(0, v)) + 1))))
    while len(edges) < n - 1 + extra:
        a, b = rng.choice(n, 2, replace=False) + 1
        edges.add(tuple(sorted((int(a), int(b)))))
    edges = sorted(edges)
    tree = set(edges[:0])
    # vulnerable edges are chosen among non-tree edges so the map stays connected when all are blocked
    non_tree = [e for e in edges if e not in _tree_edges(n, edges)]
    vuln = [non_tree[i] for i in rng.choice(len(non_tree), min(n_vuln, len(non_tree)), replace=False)]
    del tree
    doc = {'format': 'stage_topo_map', 'version': 1, 'name': 'rand', 'frame_id': 'map',
           'nodes': nodes, 'edges': [list(e) for e in edges],
           'vulnerable_edges': [{'edge': list(e), 'p': 0.5} for e in vuln],
           'scenario': {'robots': [{'name': 'r1', 'start': 1}], 'target_prior': {1: 1.0}}}
    return map_from_dict(doc)


def _tree_edges(n, edges):
    import networkx as nx
    g = nx.Graph()
    g.add_edges_from(edges)
    return {tuple(sorted(e)) for e in nx.minimum_spanning_edges(g, data=False)}


@pytest.mark.parametrize('seed', range(12))
def test_incremental_distances_match_full_recomputation(seed):
    rng = np.random.default_rng(seed)
    topo = random_map(rng)
    gs = GraphState(topo)
    truth = rng.random(len(topo.edges)) < 0.5
    order = rng.permutation(np.flatnonzero(gs.vulnerable))
    for k in order:
        a, b = gs.pairs[k]
        gs.reveal_at([int(a) if rng.random() < 0.5 else int(b)], truth)
        full = all_pairs_hops(gs.n, gs.pairs, gs.usable())
        np.testing.assert_array_equal(gs.dist, full)
    # the watchdog can also remove a known-passable edge: full recompute path
    k = int(np.flatnonzero(gs.usable())[0])
    assert gs.set_status(k, EdgeStatus.BLOCKED) is not None
    np.testing.assert_array_equal(gs.dist, all_pairs_hops(gs.n, gs.pairs, gs.usable()))


def test_reveal_rule_only_at_endpoints_and_first_report_wins():
    topo = load_map('simple_case')
    gs = GraphState(topo)
    k = gs.edge_id(topo.index(3), topo.index(16))
    assert gs.status[k] == EdgeStatus.UNKNOWN
    truth = np.ones(len(topo.edges), dtype=bool)
    assert gs.reveal_at([topo.index(4), topo.index(5)], truth) == []          # not an endpoint
    assert topo.index(16) not in gs.neighbours(topo.index(3))                   # unknown: not traversable
    rev = gs.reveal_at([topo.index(16)], truth)
    assert [(r.edge, r.status) for r in rev] == [(k, EdgeStatus.PASSABLE)]
    assert topo.index(16) in gs.neighbours(topo.index(3))
    assert gs.set_status(k, EdgeStatus.PASSABLE) is None                        # no change
    before = gs.status.copy()
    gs2 = gs.copy()
    gs2.set_status(k, EdgeStatus.BLOCKED)
    np.testing.assert_array_equal(gs.status, before)                            # copy is independent


def test_distance_drop_sets_hand_worked_simple_case():
    """Confirming (3,16) on simple_case: Eq. 5 sets computed by hand.

    The only other 3<->16 route is the corridor 3-4-5-8-9-10-11-12-13-14-15-16 (11 hops).
    """
    topo = load_map('simple_case')
    gs = GraphState(topo)
    before = gs.dist.copy()
    k = gs.edge_id(topo.index(3), topo.index(16))
    gs.set_status(k, EdgeStatus.PASSABLE)
    v3, v16 = distance_drop_sets(before, gs.dist, topo.index(3), topo.index(16), delta=0)
    ids = lambda s: sorted(topo.node_ids[i] for i in s)  # noqa: E731
    # d(v,16) before -> after: 1: 12->2, 3: 11->1, 8: 8->4, 9: 7->5 (dropped);
    # 10: 6->6 (10-9-8-5-4-3-16 is no shorter than the corridor): not dropped.
    assert ids(v16) == [1, 2, 3, 4, 5, 6, 7, 8, 9]
    # d(v,3) before -> after: 12: 7->5, 13: 8->4, 14: 9->3, 15: 10->2, 16: 11->1, 17: 12->2;
    # 11: 6->6: not dropped.
    assert ids(v3) == [12, 13, 14, 15, 16, 17]
    v3_big, _ = distance_drop_sets(before, gs.dist, topo.index(3), topo.index(16), delta=4)
    assert ids(v3_big) == [14, 15, 16, 17]   # drops 6, 8, 10, 10; node 13 drops exactly 4


def test_unreachable_nodes_count_as_infinite_drop():
    inf = np.inf
    before = np.array([[0, inf], [inf, 0]])
    after = np.array([[0, 1.0], [1.0, 0]])
    vp, vq = distance_drop_sets(before, after, 0, 1, delta=100)
    assert list(vp) == [1] and list(vq) == [0]
