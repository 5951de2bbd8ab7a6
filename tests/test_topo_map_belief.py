"""Target motion and belief against hand-worked examples."""
import numpy as np
import pytest

from topo_map.belief import (TargetBelief, belief_edge_weights, belief_step, observe_empty,
                             transition_matrix)
from topo_map.graph_state import EdgeStatus, GraphState
from topo_map.loader import map_from_dict


def path_map(motion='random_walk', vulnerable=(), extra_edges=()):
    """Path 1-2-3-4 (dense 0..3) plus ``extra_edges``, prior 0.5 on nodes 3 and 4."""
    doc = {'format': 'stage_topo_map', 'version': 1, 'name': 'path', 'frame_id': 'map',
           'nodes': [{'id': i, 'x': float(i), 'y': 0.0} for i in range(1, 5)],
           'edges': [[1, 2], [2, 3], [3, 4]] + [list(e) for e in extra_edges],
           'vulnerable_edges': [{'edge': list(e), 'p': 0.5} for e in vulnerable],
           'scenario': {'robots': [{'name': 'r1', 'start': 1}], 'target_prior': {3: 0.5, 4: 0.5},
                        'target_motion': {'model': motion}}}
    return map_from_dict(doc)


def test_random_walk_matrix_closed_neighbourhood():
    g = transition_matrix(path_map(), np.ones(3, dtype=bool))
    expected = np.array([[1 / 2, 1 / 2, 0, 0],
                         [1 / 3, 1 / 3, 1 / 3, 0],
                         [0, 1 / 3, 1 / 3, 1 / 3],
                         [0, 0, 1 / 2, 1 / 2]])
    np.testing.assert_allclose(g, expected)
    # a blocked edge (2,3) is never crossed by the true target
    g = transition_matrix(path_map(), np.array([True, False, True]))
    assert g[1, 2] == 0 and g[2, 1] == 0
    np.testing.assert_allclose(g.sum(1), 1)


def test_belief_two_steps_hand_worked():
    """Robot stays on node 3 (dense 2); target prior 0.5/0.5 on nodes 3, 4; random walk.

    t=0: observe empty at node 3 -> b = [0, 0, 0, 1].
    t=1: predict: row of node 4 = [0, 0, 1/2, 1/2]; observe node 3 empty -> [0, 0, 0, 1].
    Robot moves to node 4 instead at t=1: predict [0,0,1/2,1/2]; observe node 4 -> [0,0,1,0].
    """
    topo = path_map()
    g = transition_matrix(topo, np.ones(3, dtype=bool))
    b0 = observe_empty(topo.prior_vector(), [2])
    np.testing.assert_allclose(b0, [0, 0, 0, 1])
    np.testing.assert_allclose(belief_step(b0, g, [2]), [0, 0, 0, 1])
    np.testing.assert_allclose(belief_step(b0, g, [3]), [0, 0, 1, 0])
    # From the prior with a robot at node 1: predict = [0, 1/6, 1/6+1/4, 1/6+1/4]... hand values:
    b = belief_step(observe_empty(topo.prior_vector(), [0]), g, [0])
    # prior [0,0,.5,.5] @ g = [0, .5/3, .5/3+.5/2, .5/3+.5/2] = [0, 1/6, 5/12, 5/12]
    np.testing.assert_allclose(b, [0, 1 / 6, 5 / 12, 5 / 12])


def test_belief_uses_prior_weight_for_unknown_edges_and_truth_once_known():
    topo = path_map(vulnerable=[(3, 4)], extra_edges=[(4, 1)])   # cycle 1-2-3-4-1
    gs = GraphState(topo)
    w = belief_edge_weights(gs)
    np.testing.assert_allclose(w, [1, 1, 0.5, 1])
    g = transition_matrix(topo, w)
    # node 4: stay 1, to 1 weight 1, to 3 weight 0.5 -> / 2.5
    np.testing.assert_allclose(g[3], [1 / 2.5, 0, 0.5 / 2.5, 1 / 2.5])
    gs.set_status(2, EdgeStatus.BLOCKED)
    g = transition_matrix(topo, belief_edge_weights(gs))
    np.testing.assert_allclose(g[3], [1 / 2, 0, 0, 1 / 2])
    tb = TargetBelief(topo, robot_nodes=[0])
    tb.step(gs, [1])
    assert tb.b[1] == 0 and pytest.approx(tb.b.sum()) == 1


def test_stationary_and_observe_all_mass_gone():
    topo = path_map('stationary')
    np.testing.assert_array_equal(transition_matrix(topo, np.ones(3)), np.eye(4))
    b = observe_empty(topo.prior_vector(), [2, 3])
    assert b.sum() == 0
