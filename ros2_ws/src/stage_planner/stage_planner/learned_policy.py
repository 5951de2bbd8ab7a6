"""Policy wrapper around a trained :class:`stage_planner.actor.Actor` (implements ``policy.Policy``).

``act(obs, rng, greedy=True) -> [B, N]`` int64 slots: greedy = masked argmax of the actor's logits,
else a sample from the masked softmax drawn with the caller's numpy ``rng`` (so evaluation is
reproducible from the evaluator's seed). Invalid slots can never be chosen.

``structure_blind=True`` (the CE-PG-like baseline) rewrites the observation before the actor
sees it, see :func:`blind_observation`.
"""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np
import torch

from .actor import Actor
from .observation import BLOCKED, PASSABLE, UNKNOWN, MapStatic, Obs, build_observation
from .policy import masked_argmax, sample_masked

OBS_KEYS = ('team_feat', 'self_feat', 'adj', 'lr_adj', 'action_nodes', 'action_mask', 'positions', 't')


EXTRA_TEAM = 3   # belief-distance features appended to team_feat (see :func:`belief_distance_features`)


def belief_distance_features(obs: Obs) -> np.ndarray:
    """``[B, n, EXTRA_TEAM]`` float32 per-node features added by the learning core (adapter on top of
    OBS_VERSION 1; documented here because the observation module does not carry them):

    0. expected hop distance from v to the target under the belief, on G_t:
       ``sum_u b(u) min(d(v, u), n) / n`` (unreachable counts n);
    1. the same on the optimistic graph (unknown edges passable);
    2. optimistic hop distance from v to the nearest node with belief mass, / n.

    Why: the k-hop GAT sees only k hops, so on a long corridor both neighbours of a robot look
    identical; these features break that symmetry (which way the belief mass lies) for any map size.
    """
    n = obs.belief.shape[1]
    b = obs.belief.astype(np.float64)
    d = np.minimum(obs.dist, n) / n                                 # [B, n, n], inf -> 1
    do = np.minimum(obs.dist_opt, n) / n
    out = np.empty(b.shape + (EXTRA_TEAM,), np.float32)
    out[..., 0] = np.einsum('bvu,bu->bv', d, b)
    out[..., 1] = np.einsum('bvu,bu->bv', do, b)
    out[..., 2] = np.where(b[:, None, :] > 0, do, 1.0).min(axis=2)
    return out


def obs_tensors(obs: Obs) -> Dict[str, torch.Tensor]:
    """The arrays the networks read, as torch tensors. ``team_feat`` gets the
    :func:`belief_distance_features` appended: ``[B, n, F_TEAM + EXTRA_TEAM]``."""
    out = {k: torch.from_numpy(np.ascontiguousarray(getattr(obs, k))) for k in OBS_KEYS}
    out['team_feat'] = torch.from_numpy(np.concatenate([obs.team_feat, belief_distance_features(obs)], -1))
    return out


def actor_args(ot: Dict[str, torch.Tensor]):
    """Positional arguments of :meth:`Actor.forward` from :func:`obs_tensors` output."""
    return (ot['team_feat'], ot['self_feat'], ot['adj'], ot['lr_adj'], ot['action_nodes'],
            ot['action_mask'], ot['positions'], ot['t'])


def blind_observation(static: MapStatic, obs: Obs) -> Obs:
    """Structure-blind view (CE-PG-like baseline): the policy never learns what was revealed.

    Every vulnerable edge is shown with status UNKNOWN (its prior), so G_t = the prior graph of
    non-vulnerable edges only, every distance feature is the prior one, no mediator is active
    (lr_adj = self loops only). Positions, belief and t are the real ones; the *action mask and
    action nodes are the real ones* (the robot still cannot drive through an edge it has not
    confirmed, and it can use one it has confirmed), so only the features are blinded.
    """
    st = np.where(static.vulnerable[None, :], UNKNOWN, obs.status).astype(obs.status.dtype)
    B = obs.B
    blind = build_observation(static, st, obs.positions, obs.belief, obs.t,
                              np.zeros((B, static.M, static.n), bool))
    blind.action_nodes = obs.action_nodes
    blind.action_mask = obs.action_mask
    return blind


class LearnedPolicy:
    """Greedy/sampling policy over a trained actor; ``name`` is shown by the evaluator."""

    def __init__(self, actor: Actor, static: Optional[MapStatic] = None, structure_blind: bool = False,
                 name: str = 'stage'):
        self.actor = actor.eval()
        self.static = static
        self.structure_blind = structure_blind
        if structure_blind and static is None:
            raise ValueError('structure_blind policy needs the MapStatic')
        self.name = name

    @torch.no_grad()
    def logits(self, obs: Obs) -> np.ndarray:
        """``[B, N, A]`` float64 logits (-inf at invalid slots)."""
        if self.structure_blind:
            obs = blind_observation(self.static, obs)
        return self.actor(*actor_args(obs_tensors(obs))).double().numpy()

    def act(self, obs: Obs, rng: np.random.Generator, greedy: bool = True) -> np.ndarray:
        lg = self.logits(obs)
        lg = np.where(np.isfinite(lg), lg, -1e30)   # sample_masked/argmax mask anyway
        if greedy:
            return masked_argmax(lg, obs.action_mask)
        return sample_masked(lg, obs.action_mask, rng)


__all__ = ['LearnedPolicy', 'obs_tensors', 'actor_args', 'blind_observation', 'PASSABLE', 'BLOCKED']
