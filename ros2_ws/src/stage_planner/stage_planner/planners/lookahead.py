"""One-step lookahead over a base policy's simulated continuations (policy improvement by rollout).

At a team step each robot in turn (the earlier robots' new moves fixed, the later ones' from the
base policy) scores every valid move by ``samples`` continuations of the base policy from the
team's knowledge (:meth:`SearchEnv.continue_from`: unknown edges drawn from their prior, the
target's posterior propagated exactly on each drawn graph), and takes the move with the lowest mean
expected capture time. All candidates of an episode share the same graph draws (common random
numbers), so their difference is not drowned by the draws' noise. Only the team's knowledge is
read, never an episode's true statuses or target: this is a planner, usable wherever the knowledge
is at hand.

Cost per team step: ``sum_i (valid moves of robot i) x samples`` continuations of at most T steps
of the base policy, batched in one env per robot.
"""
from __future__ import annotations

import hashlib

import numpy as np

from topo_map.map_model import TopoMap

from stage_planner.core.env import EnvConfig, Knowledge, SearchEnv
from stage_planner.core.observation import MapStatic, Obs
from stage_planner.core.policy import Policy


def expected_remaining_time(sim: SearchEnv, obs: Obs, first: np.ndarray, base: Policy,
                            rng: np.random.Generator) -> np.ndarray:
    """``[B]`` expected moves until capture (T - t if never) of ``sim``'s episodes (just started by
    :meth:`SearchEnv.continue_from`, ``obs`` its observation) after the moves ``first [B, N]`` and
    then the base policy: the sum over moves of P(not caught before that move)."""
    alive, total = np.ones(sim.B), np.zeros(sim.B)
    a = first
    while not sim.done.all():
        live = ~sim.done
        obs, _, _, info = sim.step(a)
        total += np.where(live, alive, 0.0)
        alive = alive * info['survival']
        a = base.act(obs, rng, greedy=True)
    return total


class RolloutLookahead:
    """Lookahead planner over ``base`` (a trained actor or a shipped planner); ``samples`` graph
    draws per episode and step."""

    def __init__(self, topo: TopoMap, base: Policy, samples: int = 8):
        if not isinstance(samples, int) or samples < 1:
            raise ValueError(f'lookahead samples must be an integer >= 1, got {samples!r}')
        self.topo, self.base, self.samples = topo, base, samples
        self.name = f'lookahead[{getattr(base, "name", "base")}, {samples}]'

    def actions(self, knowledge: Knowledge, obs: Obs, live: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``[B, N]`` moves for the team states ``knowledge`` (``obs`` = its observation) at the
        episodes where ``live [B]``; elsewhere the base policy's moves."""
        chosen = self.base.act(obs, rng, greedy=True)
        live = np.flatnonzero(live)
        if not len(live):
            return chosen
        E, N, M = knowledge.static.E, knowledge.static.N, self.samples
        u = rng.random((knowledge.B, M, E))                     # graph draws, shared by all candidates
        for i in range(N):
            rows, cand = np.nonzero(obs.action_mask[live, i])    # every valid move of robot i
            rows = live[rows]
            rep = np.repeat(rows, M)
            first = chosen[rep].copy()
            first[:, i] = np.repeat(cand, M)
            sim = SearchEnv(self.topo, EnvConfig(batch_size=len(rep), horizon=knowledge.static.T,
                                                 expected_capture=True))
            start = sim.continue_from(knowledge, rep, u[rows].reshape(-1, E))
            cost = expected_remaining_time(sim, start, first, self.base, rng).reshape(-1, M).mean(axis=1)
            # lowest cost per episode (ties: the lowest slot), episodes in ``rows`` are contiguous
            order = np.lexsort((cand, cost, rows))
            first_of = np.ones(len(order), bool)
            first_of[1:] = rows[order][1:] != rows[order][:-1]
            best = order[first_of]
            chosen[rows[best], i] = cand[best]
        return chosen


class LookaheadPolicy:
    """:class:`RolloutLookahead` as a :class:`~stage_planner.core.policy.Policy`: it reads only the
    observation (:meth:`Knowledge.from_observation`), so the evaluator, the benchmark and the
    planner node run it like any other policy. The graph draws are seeded from ``seed`` and the
    observation's own content, so every robot of a team that shares one knowledge computes the
    same team moves, and a replay is exact."""

    def __init__(self, topo: TopoMap, base: Policy, samples: int = 8, seed: int = 0):
        self.la = RolloutLookahead(topo, base, samples)
        self.static = MapStatic.from_topo(topo)
        self.seed, self.name = int(seed), self.la.name

    def act(self, obs: Obs, rng: np.random.Generator = None, greedy: bool = True) -> np.ndarray:
        k = Knowledge.from_observation(self.static, obs)
        live = (obs.t < self.static.T) & (obs.belief.sum(axis=1) > 0)
        digest = np.frombuffer(hashlib.sha256(b''.join(np.ascontiguousarray(a).tobytes() for a in
                                                       (obs.t, obs.positions, obs.status))).digest()[:8], np.uint64)
        return self.la.actions(k, obs, live, np.random.default_rng([self.seed, int(digest[0])]))
