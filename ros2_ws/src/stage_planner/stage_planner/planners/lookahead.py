"""One-step lookahead over a base policy's simulated continuations (policy improvement by rollout).

At a team step each robot in turn (the earlier robots' new moves fixed, the later ones' from the
base policy) scores every valid move by continuations of the base policy from the team's knowledge
(:meth:`SearchEnv.continue_from`: the target's posterior propagated exactly on each graph), and
takes the move with the lowest expected capture time. The graphs are every joint outcome of the
unknown edges, weighted by its prior, when there are at most ``samples`` of them (the expectation
is then exact), else ``samples`` prior draws (:func:`graph_outcomes`). All candidates of an episode
share the same graphs (common random numbers), so their difference is not drowned by the draws'
noise. Only the team's knowledge is read, never an episode's true statuses or target: this is a
planner, usable wherever the knowledge is at hand.

Cost per team step: at most ``sum_i (valid moves of robot i) x samples`` continuations of at most T
steps of the base policy, batched in one env per robot; the base's own move of robots after the
first is not re-simulated (it is the team move already scored).
"""
from __future__ import annotations

import hashlib
from typing import Tuple

import numpy as np

from topo_map.map_model import TopoMap

from stage_planner.core.env import UNKNOWN, EnvConfig, Knowledge, SearchEnv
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


def graph_outcomes(knowledge: Knowledge, episodes: np.ndarray, samples: int,
                   rng: np.random.Generator) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The graphs a continuation of each of ``episodes [K]`` is scored on, with their weights.

    An episode whose uncertain edges (UNKNOWN, vulnerable, prior strictly between 0 and 1) have at
    most ``samples`` joint outcomes gets every outcome, weighted by its prior probability: the
    expectation is then exact. Otherwise it gets ``samples`` prior draws, equal draws merged (their
    weights added). Returns ``uniforms [S, E]`` (passable iff ``u < prior``, as
    :meth:`SearchEnv.continue_from` reads them), ``weight [S]`` (summing to 1 per episode),
    ``start [K]`` and ``count [K]``: episode k's outcomes are rows ``start[k] : start[k] + count[k]``.
    ``rng`` is drawn from the same amount whatever the knowledge, so common random numbers hold.
    """
    s = knowledge.static
    prior = s.prior
    draws = rng.random((len(episodes), samples, s.E))
    uncertain = (knowledge.status[episodes] == UNKNOWN) & s.vulnerable[None] & (prior > 0) & (prior < 1)
    us, ws, count = [], [], np.zeros(len(episodes), np.int64)
    for k in range(len(episodes)):
        unc = np.flatnonzero(uncertain[k])
        if 2 ** len(unc) <= samples:
            bits = (np.arange(2 ** len(unc))[:, None] >> np.arange(len(unc))[None]) & 1   # [C, U], 1 = passable
            u = np.full((len(bits), s.E), 0.5)
            u[:, unc] = 1.0 - bits
            w = np.prod(np.where(bits == 1, prior[unc], 1.0 - prior[unc]), axis=1)
        else:
            _, first, n_equal = np.unique(draws[k][:, unc] < prior[unc], axis=0, return_index=True,
                                          return_counts=True)
            u, w = draws[k][first], n_equal / samples
        us.append(u)
        ws.append(w)
        count[k] = len(w)
    return np.concatenate(us), np.concatenate(ws), np.cumsum(count) - count, count


class RolloutLookahead:
    """Lookahead planner over ``base`` (a trained actor or a shipped planner); at most ``samples``
    graphs per episode and step (:func:`graph_outcomes`). A robot leaves the base's move only for
    an expected gain of more than ``min_gain`` moves (0: any strict gain; a tie keeps the base's
    move, so the planner does not wander between equally good moves)."""

    def __init__(self, topo: TopoMap, base: Policy, samples: int = 8, min_gain: float = 0.0):
        if not isinstance(samples, int) or samples < 1:
            raise ValueError(f'lookahead samples must be an integer >= 1, got {samples!r}')
        if not min_gain >= 0:
            raise ValueError(f'lookahead min_gain must be >= 0 (moves), got {min_gain!r}')
        self.topo, self.base, self.samples, self.min_gain = topo, base, samples, float(min_gain)
        self.name = f'lookahead[{getattr(base, "name", "base")}, {samples}]'

    def actions(self, knowledge: Knowledge, obs: Obs, live: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``[B, N]`` moves for the team states ``knowledge`` (``obs`` = its observation) at the
        episodes where ``live [B]``; elsewhere the base policy's moves."""
        chosen = self.base.act(obs, rng, greedy=True)
        live = np.flatnonzero(live)
        if not len(live):
            return chosen
        uni, weight, start, count = graph_outcomes(knowledge, live, self.samples, rng)
        slot = np.full(knowledge.B, -1)
        slot[live] = np.arange(len(live))
        best_cost = None                 # [len(live)] cost of the team moves chosen so far
        for i in range(knowledge.static.N):
            rows, cand = np.nonzero(obs.action_mask[live, i])    # every valid move of robot i
            rows = live[rows]
            if best_cost is not None:    # the base's move of robot i: the team moves already scored
                known = cand == chosen[rows, i]
                rows, cand = rows[~known], cand[~known]
            k = slot[rows]
            lens = count[k]
            pair = np.repeat(np.arange(len(rows)), lens)             # candidate of each continuation
            outcome = np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens, lens) + np.repeat(start[k], lens)
            first = chosen[rows[pair]].copy()
            first[:, i] = cand[pair]
            cost = np.zeros(len(rows))
            if len(pair):
                sim = SearchEnv(self.topo, EnvConfig(batch_size=len(pair), horizon=knowledge.static.T,
                                                     expected_capture=True))
                t0 = sim.continue_from(knowledge, rows[pair], uni[outcome])
                steps = expected_remaining_time(sim, t0, first, self.base, rng)
                cost = np.bincount(pair, weights=weight[outcome] * steps, minlength=len(rows))
            if best_cost is not None:
                rows, cand = np.concatenate([rows, live]), np.concatenate([cand, chosen[live, i]])
                cost = np.concatenate([cost, best_cost])
            base_cost = np.zeros(knowledge.B)       # of the base's move (valid, so scored, in every episode)
            is_base = cand == chosen[rows, i]
            base_cost[rows[is_base]] = cost[is_base]
            # lowest cost per episode (ties: the lowest slot); kept only if it gains more than min_gain
            order = np.lexsort((cand, cost, rows))
            first_of = np.ones(len(order), bool)
            first_of[1:] = rows[order][1:] != rows[order][:-1]
            best = order[first_of]
            b = rows[best]
            take = base_cost[b] - cost[best] > self.min_gain
            chosen[b[take], i] = cand[best][take]
            best_cost = np.where(take, cost[best], base_cost[b])
        return chosen


class LookaheadPolicy:
    """:class:`RolloutLookahead` as a :class:`~stage_planner.core.policy.Policy`: it reads only the
    observation (:meth:`Knowledge.from_observation`), so the evaluator, the benchmark and the
    planner node run it like any other policy. The graph draws are seeded from ``seed`` and the
    observation's own content, so every robot of a team that shares one knowledge computes the
    same team moves, and a replay is exact. ``takes_live``: inside an env loop it is told which
    episodes still run (:func:`~stage_planner.core.policy.act_live`) and scores only those."""

    takes_live = True

    def __init__(self, topo: TopoMap, base: Policy, samples: int = 8, seed: int = 0, min_gain: float = 0.0):
        self.la = RolloutLookahead(topo, base, samples, min_gain)
        self.static = MapStatic.from_topo(topo)
        self.seed, self.name = int(seed), self.la.name

    def act(self, obs: Obs, rng: np.random.Generator = None, greedy: bool = True,
            live: np.ndarray = None) -> np.ndarray:
        """``[B, N]`` team moves; ``live [B]`` (default: every episode with time and target mass
        left) the episodes to plan for, the others get the base policy's moves."""
        k = Knowledge.from_observation(self.static, obs)
        running = (obs.t < self.static.T) & (obs.belief.sum(axis=1) > 0)
        live = running if live is None else running & np.asarray(live, bool)
        digest = np.frombuffer(hashlib.sha256(b''.join(np.ascontiguousarray(a).tobytes() for a in
                                                       (obs.t, obs.positions, obs.status))).digest()[:8], np.uint64)
        return self.la.actions(k, obs, live, np.random.default_rng([self.seed, int(digest[0])]))
