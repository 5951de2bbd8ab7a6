"""Team-distance features: how close the *team* gets to the target after a move (``team_distance``).

Why: the per-node belief-distance features (:func:`stage_planner.learning.learned_policy.belief_distance_features`)
say how far a node is from the belief mass, not from the mass a teammate does not already cover.
On the lab map robot 2 at node 3 sees node 2 as closer to the belief (10 and 16 mixed) than node
5, although robot 1 is about to take node 10; the k-hop GAT cannot see either target. The feature
below is the team's expected distance to the target when every robot stands at a given node:

    D(b, positions) = sum_w b(w) * min_j d(positions_j, w) / n        (unreachable counts n)

on G_t and on the optimistic graph (unknown edges passable): 2 channels.

Shapes (B episodes, N robots, A action slots, n nodes, C joint actions):
    act_dist [B, N, A, n, 2]  min(d(action_nodes[b, i, a], w), n) / n for both graphs
    belief   [B, n]
    actor:   :func:`actor_features`   -> [B, N, A, 2]  robot i moves to slot a, teammates stay
    critic:  :func:`joint_features`   -> [B, 2]        the joint action taken
             :func:`counterfactual_features` -> [B, N, A, 2]  robot i's slot replaced by a
"""
from __future__ import annotations

import numpy as np
import torch

F_ACT = 2       # channels: G_t, optimistic graph


def action_distances(obs) -> np.ndarray:
    """``[B, N, A, n, 2]`` float32 from an :class:`~stage_planner.core.observation.Obs`."""
    B, N, A = obs.action_nodes.shape
    n = obs.belief.shape[1]
    bi = np.arange(B)[:, None, None]
    out = np.empty((B, N, A, n, F_ACT), np.float32)
    out[..., 0] = np.minimum(obs.dist[bi, obs.action_nodes], float(n)) / n
    out[..., 1] = np.minimum(obs.dist_opt[bi, obs.action_nodes], float(n)) / n
    return out


def _expect(belief: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
    """``sum_w b(w) d[..., w, c]``: ``belief [B, n]``, ``d [B, K..., n, 2]`` -> ``[B, K..., 2]``."""
    shape = (belief.shape[0],) + (1,) * (d.dim() - 3) + (belief.shape[1], 1)
    return (d * belief.view(shape)).sum(-2)


def _chosen(act_dist: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """``[B, N, n, 2]``: each robot's row for its slot in ``actions [B, N]``."""
    B, N, A, n, F = act_dist.shape
    return torch.gather(act_dist, 2, actions.view(B, N, 1, 1, 1).expand(B, N, 1, n, F)).squeeze(2)


def _others_min(rows: torch.Tensor) -> torch.Tensor:
    """``rows [B, N, n, 2]`` -> ``[B, N, n, 2]``: min over the teammates j != i (n/n = 1 if none)."""
    N = rows.shape[1]
    if N == 1:
        return torch.ones_like(rows)
    eye = torch.eye(N, dtype=torch.bool, device=rows.device).view(1, N, N, 1, 1)
    r = rows.unsqueeze(1).expand(-1, N, -1, -1, -1).masked_fill(eye, float('inf'))   # [B, i, j, n, 2]
    return r.min(2).values


def actor_features(act_dist: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
    """``[B, N, A, 2]``: robot i at slot a's node, every teammate where it stands (slot 0)."""
    stay = act_dist[:, :, 0]                                     # [B, N, n, 2]
    others = _others_min(stay).unsqueeze(2)                      # [B, N, 1, n, 2]
    return _expect(belief, torch.minimum(act_dist, others))


def joint_features(act_dist: torch.Tensor, belief: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """``[B, 2]`` for the joint action ``actions [B, N]``."""
    return _expect(belief, _chosen(act_dist, actions).min(1).values)


def counterfactual_features(act_dist: torch.Tensor, belief: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """``[B, N, A, 2]``: robot i takes slot a, teammates keep their slots in ``actions``."""
    others = _others_min(_chosen(act_dist, actions)).unsqueeze(2)   # [B, N, 1, n, 2]
    return _expect(belief, torch.minimum(act_dist, others))
