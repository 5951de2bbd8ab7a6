"""Policy wrapper around a trained :class:`stage_planner.learning.actor.Actor` (implements ``policy.Policy``).

``act(obs, rng, greedy=True) -> [B, N]`` int64 slots: greedy = masked argmax of the actor's logits,
else a sample from the masked softmax drawn with the caller's numpy ``rng`` (so evaluation is
reproducible from the evaluator's seed). Invalid slots can never be chosen.

``structure_blind=True`` (the CE-PG-like baseline) rewrites the observation before the actor
sees it, see :func:`blind_observation`.
"""
from __future__ import annotations

import dataclasses
from typing import Dict, Optional, Tuple

import numpy as np
import torch

from stage_planner.learning.actor import Actor
from stage_planner.learning.coordination import action_distances, actor_features
from stage_planner.core.observation import BLOCKED, PASSABLE, UNKNOWN, MapStatic, Obs, build_observation
from stage_planner.core.policy import masked_argmax, sample_masked

OBS_KEYS = ('team_feat', 'self_feat', 'adj', 'lr_adj', 'action_nodes', 'action_mask', 'positions', 't')


EXTRA_TEAM = 3   # belief-distance features appended to team_feat (see :func:`belief_distance_features`)


def belief_distance_features(obs: Obs) -> np.ndarray:
    """``[B, n, EXTRA_TEAM]`` float32 per-node features appended to ``team_feat`` (part of OBS_VERSION 1,
    see the observation module's docstring; pinned by tests/test_obs_version_pin.py):

    0. expected hop distance from v to the target under the belief, on G_t:
       ``sum_u b(u) min(d(v, u), n) / n`` (unreachable counts n);
    1. the same on the optimistic graph (unknown edges passable);
    2. optimistic hop distance from v to the nearest node with belief mass, / n.

    Why: the k-hop GAT sees only k hops, so on a long corridor both neighbours of a robot look
    identical; these features break that symmetry (which way the belief mass lies) for any map size.
    """
    B, n = obs.belief.shape
    b = obs.belief.astype(np.float64)
    out = np.empty((B, n, EXTRA_TEAM), np.float32)
    if n <= 256:   # small maps: one vectorised pass over the whole batch
        d = np.minimum(obs.dist, float(n))
        do = np.minimum(obs.dist_opt, float(n))
        out[..., 0] = np.einsum('bvu,bu->bv', d, b) / n
        out[..., 1] = np.einsum('bvu,bu->bv', do, b) / n
        out[..., 2] = np.where(b[:, None, :] > 0, do, float(n)).min(axis=2) / n
        return out
    for k in range(B):
        supp = np.flatnonzero(b[k] > 0)
        if len(supp) == 0:
            out[k] = 1.0
            continue
        # only the belief-support columns matter (small early in an episode; n can be 2000)
        d = np.minimum(obs.dist[k][:, supp], float(n))             # inf -> n
        do = np.minimum(obs.dist_opt[k][:, supp], float(n))
        out[k, :, 0] = d @ b[k, supp] / n
        out[k, :, 1] = do @ b[k, supp] / n
        out[k, :, 2] = do.min(axis=1) / n
    return out


def obs_tensors(obs: Obs, team_distance: bool = False) -> Dict[str, torch.Tensor]:
    """The arrays the networks read, as torch tensors. ``team_feat`` gets the
    :func:`belief_distance_features` appended: ``[B, n, F_TEAM + EXTRA_TEAM]``; ``team_distance``
    adds ``act_dist``, ``belief`` and ``act_feat`` (:mod:`stage_planner.learning.coordination`)."""
    out = {k: torch.from_numpy(np.ascontiguousarray(getattr(obs, k))) for k in OBS_KEYS}
    out['team_feat'] = torch.from_numpy(np.concatenate([obs.team_feat, belief_distance_features(obs)], -1))
    if team_distance:
        out['act_dist'] = torch.from_numpy(action_distances(obs))
        out['belief'] = torch.from_numpy(obs.belief.astype(np.float32))
        out['act_feat'] = actor_features(out['act_dist'], out['belief'])
    return out


def actor_args(ot: Dict[str, torch.Tensor]):
    """Positional arguments of :meth:`Actor.forward` from :func:`obs_tensors` output."""
    return (ot['team_feat'], ot['self_feat'], ot['adj'], ot['lr_adj'], ot['action_nodes'],
            ot['action_mask'], ot['positions'], ot['t'], ot.get('act_feat'))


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


def distinct_states(obs: Obs) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """``(first [U], inverse [B])``: episodes ``first`` hold the U distinct team-knowledge states of the
    batch and episode b's state is that of ``first[inverse[b]]``; None if all B are distinct.

    Everything an actor reads (:func:`obs_tensors`, :func:`blind_observation`) is a function of
    ``(status, positions, belief, t)`` and the mediators' drop sets (``lr_adj[:, :n, n:]``), the
    observation module's contract; greedy evaluation batches repeat few states (simple_case, 1,000
    episodes: a few dozen), so the actor runs once per distinct state.
    """
    B, n = obs.belief.shape
    if B < 2:
        return None
    parts = [obs.status, obs.positions, obs.belief, obs.t[:, None], obs.lr_adj[:, :n, n:]]
    key = np.concatenate([np.ascontiguousarray(p).reshape(B, -1).view(np.uint8) for p in parts], axis=1)
    pad = -key.shape[1] % 8
    words = np.concatenate([key, np.zeros((B, pad), np.uint8)], axis=1).view(np.uint64)
    # group by a 64-bit hash of each row (an integer sort), then check the groups row by row
    mult = np.random.default_rng(0).integers(1, 2 ** 63, size=words.shape[1], dtype=np.uint64) | np.uint64(1)
    with np.errstate(over='ignore'):
        h = (words * mult).sum(axis=1, dtype=np.uint64)
    _, first, inverse = np.unique(h, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    if not np.array_equal(words, words[first[inverse]]):      # a hash collision: exact grouping
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
    if len(first) == B:
        return None
    return first, inverse


def take_episodes(obs: Obs, idx: np.ndarray) -> Obs:
    """The observation of episodes ``idx`` only (every per-episode array indexed, ``agent_id`` kept)."""
    per_episode = {f.name: getattr(obs, f.name)[idx] for f in dataclasses.fields(obs)
                   if f.name not in ('agent_id', 'version')}
    return dataclasses.replace(obs, **per_episode)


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

    def logits(self, obs: Obs) -> np.ndarray:
        """``[B, N, A]`` float64 logits (-inf at invalid slots). Computed once per distinct state of
        the batch (:func:`distinct_states`) and broadcast back."""
        groups = distinct_states(obs)
        if groups is not None:
            return self._logits(take_episodes(obs, groups[0]))[groups[1]]
        return self._logits(obs)

    @torch.inference_mode()
    def _logits(self, obs: Obs) -> np.ndarray:
        if self.structure_blind:
            obs = blind_observation(self.static, obs)
        return self.actor(*actor_args(obs_tensors(obs, self.actor.cfg.f_act > 0))).double().numpy()

    def act(self, obs: Obs, rng: np.random.Generator, greedy: bool = True) -> np.ndarray:
        lg = self.logits(obs)
        lg = np.where(np.isfinite(lg), lg, -1e30)   # sample_masked/argmax mask anyway
        if greedy:
            return masked_argmax(lg, obs.action_mask)
        return sample_masked(lg, obs.action_mask, rng)


__all__ = ['LearnedPolicy', 'obs_tensors', 'actor_args', 'blind_observation', 'PASSABLE', 'BLOCKED']
