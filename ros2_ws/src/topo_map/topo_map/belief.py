"""Target motion model Γ and the team's Bayesian target belief.

Γ[u, v] = P(e_{t+1} = v | e_t = u), over dense node indices.

* ``stationary``: identity.
* ``random_walk``: closed-neighbourhood uniform walk; from u the target stays or moves to each
  neighbour with probability 1/(deg(u)+1). With fractional edge weights w (used for the team's
  *belief* while a vulnerable edge is unknown, w = its prior) the row is w_uv / (1 + Σ_v w_uv):
  an approximation of the mixture over unknown statuses, exact once every status is known.
* ``matrix``: the map's explicit matrix (independent of edge statuses).

Belief step (after the team moved): predict with Γ, then condition on "target not at any robot
node" (negative observations). ``capture`` is decided by the environment from the true target.
"""
from __future__ import annotations

from typing import Iterable, Optional

import numpy as np

from .graph_state import EdgeStatus, GraphState
from .map_model import MOTION_MATRIX, MOTION_RANDOM_WALK, MOTION_STATIONARY, TopoMap


def transition_matrix(topo: TopoMap, edge_weight: np.ndarray) -> np.ndarray:
    """``[n, n]`` row-stochastic Γ given per-edge weights ``[E]`` (1 = edge present, 0 = absent).

    For the true motion pass the true passability (bool); for the belief use
    :func:`belief_edge_weights`.
    """
    n = topo.num_nodes
    model = topo.scenario.target_motion.model
    if model == MOTION_STATIONARY:
        return np.eye(n)
    if model == MOTION_MATRIX:
        return np.asarray(topo.scenario.target_motion.matrix, dtype=np.float64)
    if model != MOTION_RANDOM_WALK:  # loader rejects this; guard against hand-built maps
        raise ValueError(f'unknown target motion model {model!r}')
    w = np.eye(n)
    pairs = topo.edge_index_pairs()
    ew = np.asarray(edge_weight, dtype=np.float64)
    w[pairs[:, 0], pairs[:, 1]] = ew
    w[pairs[:, 1], pairs[:, 0]] = ew
    return w / w.sum(axis=1, keepdims=True)


def belief_edge_weights(state: GraphState) -> np.ndarray:
    """``[E]`` edge weights the team uses to predict the target: known status, else the prior."""
    return np.where(state.status == EdgeStatus.UNKNOWN, state.prior,
                    (state.status == EdgeStatus.PASSABLE).astype(np.float64))


def observe_empty(belief: np.ndarray, robot_nodes: Iterable[int]) -> np.ndarray:
    """Condition ``[n]`` belief on the target not being at any of ``robot_nodes``.

    Returns a new normalised vector; all-zero if no mass remains (only possible at capture).
    """
    b = np.array(belief, dtype=np.float64)
    b[list(robot_nodes)] = 0.0
    s = b.sum()
    return b / s if s > 0 else b


def belief_step(belief: np.ndarray, gamma: np.ndarray, robot_nodes: Iterable[int]) -> np.ndarray:
    """One Bayesian step: predict ``b @ Γ``, then negative observations at ``robot_nodes``."""
    return observe_empty(np.asarray(belief) @ gamma, robot_nodes)


class TargetBelief:
    """Mutable belief over dense nodes, started from the map's prior and the robots' start nodes."""

    def __init__(self, topo: TopoMap, robot_nodes: Optional[Iterable[int]] = None):
        self.topo = topo
        b = topo.prior_vector()
        self.b = observe_empty(b, robot_nodes) if robot_nodes is not None else b

    def step(self, state: GraphState, robot_nodes: Iterable[int]) -> np.ndarray:
        gamma = transition_matrix(self.topo, belief_edge_weights(state))
        self.b = belief_step(self.b, gamma, robot_nodes)
        return self.b
