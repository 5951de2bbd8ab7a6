"""The decision-maker protocol shared by the learned actor, the baselines and the exact planner.

A policy maps an :class:`stage_planner.core.observation.Obs` batch to one action slot per robot:
``act(obs, rng, greedy) -> [B, N] int64``, always valid under ``obs.action_mask`` (slot 0 = stay is
always valid). The planner node calls it with B = 1 and uses its own robot's row.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from stage_planner.core.observation import Obs

BASELINE_PREFIX = 'baseline:'   # policy specs 'baseline:<name>' name a shipped planner (stage_planner.registry)


@runtime_checkable
class Policy(Protocol):
    name: str

    def act(self, obs: Obs, rng: np.random.Generator, greedy: bool = True) -> np.ndarray:
        """``[B, N]`` int64 action slots, valid under ``obs.action_mask``."""
        ...


def act_live(policy: Policy, obs: Obs, rng: np.random.Generator, greedy: bool, live: np.ndarray) -> np.ndarray:
    """``policy.act`` inside an env loop, where ``live [B]`` says which episodes still run (the moves
    of the others are ignored). A policy that declares ``takes_live = True`` is also given ``live``,
    so it can skip the finished episodes' work; the rest are called as usual."""
    if getattr(policy, 'takes_live', False):
        return policy.act(obs, rng, greedy=greedy, live=live)
    return policy.act(obs, rng, greedy=greedy)


def play_out(env, obs: Obs, policy: Policy, rng: np.random.Generator, greedy: bool = True, on_step=None):
    """Step ``env`` (a :class:`~stage_planner.core.env.SearchEnv`; ``obs`` its observation) with
    ``policy`` until every episode is done, and return it. ``on_step(env, live)``: called after every
    team step, ``live [B]`` the episodes that were still running at that step (what a caller records
    along the way: positions, the target's path)."""
    while not env.done.all():
        live = ~env.done
        obs, _, _, _ = env.step(act_live(policy, obs, rng, greedy, live))
        if on_step is not None:
            on_step(env, live)
    return env


def masked_argmax(logits: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``[..., A] -> [...]`` argmax over valid slots (ties -> lowest slot). Needs one valid slot per row."""
    x = np.where(mask, np.asarray(logits, dtype=np.float64), -np.inf)
    return np.argmax(x, axis=-1).astype(np.int64)


def sample_masked(logits: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``[..., A] -> [...]`` sample from softmax(logits) restricted to valid slots."""
    x = np.where(mask, np.asarray(logits, dtype=np.float64), -np.inf)
    x = x - x.max(axis=-1, keepdims=True)
    p = np.exp(x)
    p /= p.sum(axis=-1, keepdims=True)
    c = np.cumsum(p, axis=-1)
    u = rng.random(c.shape[:-1] + (1,)) * c[..., -1:]
    k = (c <= u).sum(axis=-1)
    # guard against float round-off landing on a masked trailing slot
    k = np.minimum(k, c.shape[-1] - 1)
    bad = ~np.take_along_axis(mask, k[..., None], axis=-1)[..., 0]
    if bad.any():
        k = np.where(bad, masked_argmax(x, mask), k)
    return k.astype(np.int64)


class RandomPolicy:
    """Uniform over valid slots (stay included)."""

    name = 'random'

    def act(self, obs: Obs, rng: np.random.Generator, greedy: bool = True) -> np.ndarray:
        return sample_masked(np.zeros(obs.action_mask.shape), obs.action_mask, rng)
