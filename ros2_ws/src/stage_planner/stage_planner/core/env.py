"""Batched search environment (the one episode contract shared by trainer, evaluator and sim bridge).

Semantics (docs/contracts.md "Episode semantics"), per step t -> t+1 of every unfinished episode:
  1. every robot takes an action slot (0 = stay, k = k-th map neighbour; only known-PASSABLE edges),
     all robots move simultaneously;
  2. the target moves on the TRUE graph (stationary / closed-neighbourhood random walk / matrix;
     Γ = topo_map.motion.transition_matrix(topo, true passability));
  3. capture if the target is on a robot's node (an edge swap counts only with ``swap_capture``);
  4. reveal rule: every UNKNOWN vulnerable edge incident to a robot's node gets its true status
     (broadcast: one shared :class:`Knowledge`); each newly PASSABLE vulnerable edge (p, q) records its
     STAGE Eq. 5 drop sets V_p, V_q (d_{G_{t-1}} vs d_{G_t}, all reveals of the step applied together);
  5. belief step: predict with Γ of the team's knowledge AFTER the reveals (unknown edge weight =
     prior, :func:`belief_edge_weights`), then negative observations at the robot nodes
     (:func:`observe_empty`).
t = 0: reveal at the start nodes, belief = prior conditioned on the start nodes; a target starting on a
robot's node is captured at time 0. An episode ends on capture or when t reaches T; capture time =
moves until capture, T if uncaptured. Reward = -1 per move of an unfinished episode (return = -capture
time). Finished episodes keep their state; their actions are ignored until :meth:`SearchEnv.reset`.

:class:`Knowledge` (batched) and :class:`TeamKnowledge` (one episode, for the planner node, which
rebuilds it from broadcasts) are the single code path that turns moves and reveals into the inputs
of :func:`stage_planner.core.observation.build_observation`: the reveal rule, the status-change rule
(:func:`status_may_change`), the G_t distances (incremental after a reveal, else
``MapStatic.distances``), the Eq. 5 drop sets and the belief update live here and nowhere else.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from topo_map.map_model import MOTION_MATRIX, MOTION_RANDOM_WALK, TopoMap
from topo_map.motion import transition_matrix

from stage_planner.core.observation import (BLOCKED, PASSABLE, UNKNOWN, MapStatic, Obs, build_observation,
                                            distance_drop_sets)

RevealList = List[Tuple[int, int, bool]]   # (episode, edge row, passable)


# --------------------------------------------------------------------------- knowledge rules
def status_may_change(old, new):
    """Whether a report of status ``new`` changes a known status ``old`` (ints or arrays of them).

    A known status is final (the first report wins), except that a PASSABLE edge may be downgraded
    to BLOCKED: a navigation watchdog found it impassable. Reporting UNKNOWN changes nothing.
    """
    return (old != new) & (old != BLOCKED) & (new != UNKNOWN)


def belief_edge_weights(status: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """``[..., E]`` edge weights of the team's Γ for ``status [..., E]``: the prior ``[E]`` while
    UNKNOWN, else 1 (PASSABLE) or 0 (BLOCKED)."""
    return np.where(status == UNKNOWN, prior, (status == PASSABLE).astype(np.float64))


def observe_empty(belief: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """``[K, n]`` belief ``[K, n]`` conditioned on the target not being at any of ``nodes [K, N]``
    (renormalised; a row with no mass left stays all-zero)."""
    out = np.array(belief, dtype=np.float64)
    out[np.arange(len(out))[:, None], nodes] = 0.0
    tot = out.sum(axis=1, keepdims=True)
    return np.divide(out, tot, out=np.zeros_like(out), where=tot > 0)


# --------------------------------------------------------------------------- team knowledge
class Knowledge:
    """What each team of B episodes knows (shared by all its robots).

    Arrays: status [B, E] int8, positions [B, N] int64, belief [B, n] float64, t [B] int64,
    mediators [B, M, n] bool (Eq. 5 drop set per mediator slot, see MapStatic.mediator_anchor),
    dist [B, n, n] (hops on G_t), dist_opt [B, n, n] (hops with unknown edges passable).
    """

    def __init__(self, static: MapStatic, positions: np.ndarray, delta: float = 0.0):
        pos = np.array(positions, dtype=np.int64)
        if pos.ndim != 2 or pos.shape[1] != static.N:
            raise ValueError(f'Knowledge: positions must be [B, {static.N}], got shape {pos.shape}')
        B, n = pos.shape[0], static.n
        self.static, self.delta, self.B = static, float(delta), B
        self.status = np.broadcast_to(static.initial_status(), (B, static.E)).copy()
        self.positions = pos
        self.belief = np.broadcast_to(static.target_prior, (B, n)).astype(np.float64).copy()
        self.t = np.zeros(B, np.int64)
        self.mediators = np.zeros((B, static.M, n), bool)
        self.dist = np.broadcast_to(static.dist_base, (B, n, n)).copy()
        self.dist_opt = np.broadcast_to(static.dist_full, (B, n, n)).copy()
        self._med_of_edge = {int(e): 2 * j for j, e in enumerate(static.vuln_rows)}
        self._exported: set = set()   # arrays handed out in an Obs (copy before writing)

    @classmethod
    def from_observation(cls, static: MapStatic, obs: Obs, delta: float = 0.0) -> 'Knowledge':
        """The knowledge an observation was built from (a copy): what a policy that only sees
        ``obs`` needs to simulate continuations. The drop sets of inactive mediator slots are not in
        ``obs`` and come back empty; no observation or later step reads them (a slot's set is
        recorded when its edge becomes passable, which makes it active). ``delta``: the Eq. 5
        threshold of later reveals (EnvConfig.delta)."""
        if obs.status.shape[1] != static.E or obs.belief.shape[1] != static.n or obs.N != static.N:
            raise ValueError(f'Knowledge.from_observation: the observation is not of map {static.map_name} '
                             f'with {static.N} robots')
        k = cls(static, obs.positions, delta)
        n = static.n
        k.status, k.belief, k.t = obs.status.copy(), obs.belief.copy(), obs.t.copy()
        k.mediators = np.transpose(obs.lr_adj[:, :n, n:], (0, 2, 1)).copy()
        k.dist, k.dist_opt = obs.dist.copy(), obs.dist_opt.copy()
        return k

    # ---------------------------------------------------------------- queries
    def reveal_candidates(self, active: Optional[np.ndarray] = None,
                          positions: Optional[np.ndarray] = None) -> np.ndarray:
        """``[B, E]`` bool: UNKNOWN edges incident to a robot's node (what the reveal rule shows);
        ``positions [B, N]`` defaults to the current ones."""
        pos = self.positions if positions is None else np.asarray(positions, dtype=np.int64)
        inc = self.static.incident[pos].any(axis=1)               # [B, E]
        out = inc & (self.status == UNKNOWN)
        if active is not None:
            out &= np.asarray(active, bool)[:, None]
        return out

    def observation(self) -> Obs:
        """The observation of the current knowledge. Its arrays are snapshots: later updates copy
        an exported array before writing (copy-on-write), so stored observations never change."""
        self._exported = set(self._ARRAYS)
        return build_observation(self.static, self.status, self.positions, self.belief, self.t,
                                 self.mediators, dist=self.dist, dist_opt=self.dist_opt)

    _ARRAYS = ('status', 'positions', 'belief', 't', 'mediators', 'dist', 'dist_opt')

    def _writable(self, *names: str) -> None:
        for name in names:
            if name in self._exported:
                setattr(self, name, getattr(self, name).copy())
                self._exported.discard(name)

    # ---------------------------------------------------------------- updates
    def apply_reveals(self, episodes: Sequence[int], edges: Sequence[int], passable: Sequence[bool]) -> RevealList:
        """Record edge reports (episode b, edge row e, passable?). Returns the changes actually made.

        A report changes a status only where :func:`status_may_change` allows it. All reports of one
        call count as one time step for the Eq. 5 drop sets (d before the call vs after it).
        """
        changes: RevealList = []
        if len(edges) == 0:
            return changes
        eb, ee = np.asarray(episodes, dtype=np.int64), np.asarray(edges, dtype=np.int64)
        old = self.status[eb, ee]
        new = np.where(np.asarray(passable, bool), PASSABLE, BLOCKED)
        real = status_may_change(old, new)
        if not real.any():
            return changes
        # copy-on-write only what this call will modify
        self._writable('status')
        if (real & (new == PASSABLE)).any():
            self._writable('dist', 'mediators')
        if (real & (new == BLOCKED)).any():
            self._writable('dist_opt')
            if (real & (old == PASSABLE)).any():
                self._writable('dist')
        by_ep: Dict[int, List[Tuple[int, bool]]] = {}
        for b, e, ok in zip(episodes, edges, passable):
            by_ep.setdefault(int(b), []).append((int(e), bool(ok)))
        for b, reps in by_ep.items():
            st = self.status[b]
            before = None
            added, removed, blocked = [], False, False
            for e, ok in reps:
                old, new = int(st[e]), PASSABLE if ok else BLOCKED
                if not status_may_change(old, new):
                    continue
                if new == PASSABLE:
                    if before is None:
                        before = self.dist[b].copy()
                    st[e] = PASSABLE
                    added.append(e)
                else:
                    st[e] = BLOCKED
                    removed = removed or old == PASSABLE
                    blocked = True
                changes.append((b, e, new == PASSABLE))
            if blocked:   # the optimistic graph lost edges
                self.dist_opt[b] = self.static.distances(st != BLOCKED)
            if added or removed:
                usable = st == PASSABLE
                hit = self.static.cached_distances(usable)
                if hit is not None:
                    self.dist[b] = hit
                elif removed:  # an edge left G_t (watchdog): recompute; its mediators go inactive via status
                    self.dist[b] = self.static.distances(usable)
                else:
                    for e in added:
                        self._add_edge(b, int(self.static.pairs[e, 0]), int(self.static.pairs[e, 1]))
                    self.static.cache_distances(usable, self.dist[b])
            for e in added:
                m = self._med_of_edge.get(e)
                if m is None or before is None:
                    continue
                vp, vq = distance_drop_sets(before, self.dist[b], int(self.static.pairs[e, 0]),
                                            int(self.static.pairs[e, 1]), self.delta)
                self.mediators[b, m] = False
                self.mediators[b, m, vp] = True
                self.mediators[b, m + 1] = False
                self.mediators[b, m + 1, vq] = True
        return changes

    def observe_start(self, active: Optional[np.ndarray] = None) -> None:
        """t = 0 belief: prior conditioned on 'target not at any robot node'."""
        self._observe(np.ones(self.B, bool) if active is None else np.asarray(active, bool))

    def belief_step(self, active: Optional[np.ndarray] = None) -> None:
        """Predict with Γ of the current knowledge, then negative observations at the robot nodes."""
        act = np.ones(self.B, bool) if active is None else np.asarray(active, bool)
        self._writable('belief')
        self.belief[act] = self._predict(self.belief[act], self.status[act])
        self._observe(act)

    def advance(self, new_positions: np.ndarray, episodes: Sequence[int] = (), edges: Sequence[int] = (),
                passable: Sequence[bool] = (), active: Optional[np.ndarray] = None) -> RevealList:
        """One time step of the active episodes: move, record reveals, belief step, t += 1."""
        act = np.ones(self.B, bool) if active is None else np.asarray(active, bool)
        self._writable('positions', 't')
        self.positions[act] = np.asarray(new_positions, dtype=np.int64)[act]
        self.t[act] += 1
        changes = self.apply_reveals(episodes, edges, passable)
        self.belief_step(act)
        return changes

    # ---------------------------------------------------------------- internals
    def _add_edge(self, b: int, p: int, q: int) -> None:
        d = self.dist[b]
        # A unit edge (p, q) can only shorten paths that use it once: x -> p - q -> y or x -> q - p -> y.
        via = np.minimum(d[:, [p]] + 1.0 + d[[q], :], d[:, [q]] + 1.0 + d[[p], :])
        np.minimum(d, via, out=d)

    def _predict(self, bel: np.ndarray, status: np.ndarray) -> np.ndarray:
        """``[K, n]`` b @ Γ for K episodes' ``bel [K, n]`` and ``status [K, E]``: Γ =
        topo_map.motion.transition_matrix of :func:`belief_edge_weights`, applied edge by edge
        without building the ``[K, n, n]`` matrices."""
        s = self.static
        if s.motion == MOTION_MATRIX:
            return bel @ s.motion_matrix
        if s.motion != MOTION_RANDOM_WALK or s.E == 0:
            return bel.copy()
        K, n = bel.shape
        w = belief_edge_weights(status, s.prior)                   # [K, E]
        a, c = s.pairs[:, 0], s.pairs[:, 1]
        off = (np.arange(K) * n)[:, None]
        rowsum = 1.0 + np.bincount((off + a).ravel(), w.ravel(), K * n).reshape(K, n) \
            + np.bincount((off + c).ravel(), w.ravel(), K * n).reshape(K, n)
        x = bel / rowsum
        out = x.copy()
        out += np.bincount((off + c).ravel(), (x[:, a] * w).ravel(), K * n).reshape(K, n)
        out += np.bincount((off + a).ravel(), (x[:, c] * w).ravel(), K * n).reshape(K, n)
        return out

    def _observe(self, act: np.ndarray) -> None:
        idx = np.flatnonzero(act)
        if len(idx) == 0:
            return
        self._writable('belief')
        self.belief[idx] = observe_empty(self.belief[idx], self.positions[idx])


class TeamKnowledge:
    """One episode's team knowledge (B = 1 view of :class:`Knowledge`) for the planner node.

    Rebuild it from broadcasts and call :meth:`observation` to get exactly the observation the
    environment would give. Reveals are ``(edge_row, passable)`` pairs (edge rows of
    ``topo.edge_index_pairs()``; ``MapStatic.edge_row(a, b)`` maps dense nodes to one).
    """

    def __init__(self, static: MapStatic, start_positions: Sequence[int],
                 reveals: Iterable[Tuple[int, bool]] = (), delta: float = 0.0):
        self.k = Knowledge(static, np.asarray(start_positions, dtype=np.int64)[None], delta)
        self.apply_reveals(reveals)
        self.k.observe_start()

    def apply_reveals(self, reveals: Iterable[Tuple[int, bool]]) -> List[Tuple[int, bool]]:
        """Edge reports outside a step (late broadcasts). Returns the changes made."""
        reveals = list(reveals)
        ch = self.k.apply_reveals([0] * len(reveals), [e for e, _ in reveals], [ok for _, ok in reveals])
        return [(e, ok) for _, e, ok in ch]

    def apply_step(self, new_positions: Sequence[int], reveals: Iterable[Tuple[int, bool]] = ()) -> List[Tuple[int, bool]]:
        """All robots made one move to ``new_positions [N]``; ``reveals`` seen at the new nodes."""
        reveals = list(reveals)
        ch = self.k.advance(np.asarray(new_positions, dtype=np.int64)[None], [0] * len(reveals),
                            [e for e, _ in reveals], [ok for _, ok in reveals])
        return [(e, ok) for _, e, ok in ch]

    def observation(self) -> Obs:
        return self.k.observation()

    status = property(lambda self: self.k.status[0])
    positions = property(lambda self: self.k.positions[0])
    belief = property(lambda self: self.k.belief[0])
    t = property(lambda self: int(self.k.t[0]))
    mediators = property(lambda self: self.k.mediators[0])


# --------------------------------------------------------------------------- environment
@dataclass
class EnvConfig:
    """Configuration of :class:`SearchEnv`."""

    batch_size: int = 64            # B, episodes stepped together
    seed: int = 0                   # numpy Generator seed (edge statuses, target start and motion)
    swap_capture: bool = False      # also capture when a robot and the target swap nodes in one step
    horizon: Optional[int] = None   # T; None = the map's scenario.horizon
    delta: float = 0.0              # STAGE Eq. 5 threshold for the distance-drop sets
    # Expected-capture mode (training only): the target is never caught; an episode runs until the
    # target's posterior has no mass left or t = T, and ``info['survival']`` gives P(not caught this
    # step | not caught before). The posterior is propagated on the TRUE graph (the simulator knows
    # it), so it is exact for every target motion, whatever the team knows.
    expected_capture: bool = False


@dataclass
class Scenario:
    """Fix parts of an episode at reset (dense indices).

    edge_passable: edge row -> true status for some vulnerable edges, in every episode (others are
    sampled). target_start: the target's start node in every episode. robot_starts: [N] start
    nodes. seed: reseed the env rng. Per episode instead: ``episode_passable [B, E]`` bool true
    status of every vulnerable edge (non-vulnerable entries ignored) and ``episode_targets [B]``
    target start nodes. The rng draws are the same whichever parts are fixed.
    """

    edge_passable: Dict[int, bool] = dataclasses.field(default_factory=dict)
    target_start: Optional[int] = None
    robot_starts: Optional[Sequence[int]] = None
    seed: Optional[int] = None
    episode_passable: Optional[np.ndarray] = None
    episode_targets: Optional[Sequence[int]] = None

    @classmethod
    def from_ids(cls, topo: TopoMap, passable: Iterable[Tuple[int, int]] = (),
                 blocked: Iterable[Tuple[int, int]] = (), target: Optional[int] = None,
                 robot_starts: Optional[Sequence[int]] = None, seed: Optional[int] = None) -> 'Scenario':
        """Build from map node ids, e.g. ``Scenario.from_ids(topo, blocked=[(8, 15)], target=10)``."""
        rows = {}
        for edges, ok in ((passable, True), (blocked, False)):
            for a, b in edges:
                if not (topo.has_node(a) and topo.has_node(b)):
                    raise ValueError(f'scenario: edge ({a}, {b}) names a node not in map {topo.name}')
                k = topo.edge_row(a, b)
                if k is None:
                    raise ValueError(f'scenario: ({a}, {b}) is not an edge of map {topo.name}')
                rows[k] = ok
        for nid in ([target] if target is not None else []) + list(robot_starts or []):
            if not topo.has_node(nid):
                raise ValueError(f'scenario: node {nid} is not in map {topo.name}')
        return cls(rows, None if target is None else topo.index(target),
                   None if robot_starts is None else [topo.index(v) for v in robot_starts], seed)


class SearchEnv:
    """B episodes of multi-robot search on one map (semantics in the module docstring).

    After :meth:`reset`: ``knowledge`` (:class:`Knowledge`), ``truth [B, E]`` bool true passability,
    ``target [B]`` true target node, ``done [B]``, ``captured [B]``, ``capture_time [B]`` (-1 while
    running), ``reset_reveals`` (reveals made at t = 0), ``static`` (:class:`MapStatic`).
    """

    def __init__(self, topo: TopoMap, config: EnvConfig = EnvConfig()):
        if not isinstance(config.batch_size, int) or config.batch_size < 1:
            raise ValueError(f'EnvConfig.batch_size must be an integer >= 1, got {config.batch_size!r}')
        if config.horizon is not None and (not isinstance(config.horizon, int) or config.horizon < 1):
            raise ValueError(f'EnvConfig.horizon must be None or an integer >= 1, got {config.horizon!r}')
        self.topo, self.config = topo, config
        self.static = MapStatic.from_topo(topo)
        if config.horizon is not None:
            self.static.T = int(config.horizon)
        self.B = config.batch_size
        self.rng = np.random.default_rng(config.seed)
        self.knowledge: Optional[Knowledge] = None
        s = self.static
        self._cum_matrix = np.cumsum(s.motion_matrix, axis=1) if s.motion_matrix is not None else None

    # ---------------------------------------------------------------- reset
    def reset(self, scenario: Optional[Scenario] = None) -> Obs:
        s, B = self.static, self.B
        sc = scenario or Scenario()
        self._check_scenario(sc)
        if sc.seed is not None:
            self.rng = np.random.default_rng(sc.seed)
        rng = self.rng
        truth = ~s.vulnerable[None] | (rng.random((B, s.E)) < s.prior[None])
        for e, ok in sc.edge_passable.items():
            truth[:, e] = bool(ok)
        if sc.episode_passable is not None:
            truth = ~s.vulnerable[None] | np.asarray(sc.episode_passable, bool)
        if sc.episode_targets is not None:
            target = np.asarray(sc.episode_targets, np.int64)
        elif sc.target_start is not None:
            target = np.full(B, int(sc.target_start), np.int64)
        else:
            cum = np.cumsum(s.target_prior)
            target = np.minimum(np.searchsorted(cum, rng.random(B) * cum[-1], side='right'), s.n - 1)
        starts = s.robot_starts if sc.robot_starts is None else np.asarray(sc.robot_starts, np.int64)
        self.truth, self.target = truth, target.astype(np.int64)
        self.knowledge = k = Knowledge(s, np.broadcast_to(starts, (B, s.N)), self.config.delta)
        self.reset_reveals = self._reveal(np.ones(B, bool))   # (episode, edge, passable) seen at t = 0
        k.observe_start()
        self.captured = (k.positions == self.target[:, None]).any(axis=1) & (not self.config.expected_capture)
        self.done = self.captured.copy()
        self.capture_time = np.where(self.captured, 0, -1).astype(np.int64)
        self._cum_walk = self._true_walk_cdf() if s.motion == MOTION_RANDOM_WALK else None
        # expected_capture: the exact posterior of the target given the true graph and no capture so far
        self.true_status = np.where(truth, PASSABLE, BLOCKED).astype(k.status.dtype)    # [B, E]
        self.true_belief = k.belief.copy() if self.config.expected_capture else None   # [B, n]
        return k.observation()

    def continue_from(self, knowledge: Knowledge, rows: np.ndarray, uniforms: np.ndarray) -> Obs:
        """Start this env's B episodes as continuations of ``knowledge`` at episodes ``rows [B]``
        (a team's state mid-episode), for planning by simulation: the team's knowledge is copied,
        every UNKNOWN vulnerable edge gets a true status drawn from its prior by ``uniforms [B, E]``
        (passable iff ``u < prior``; pass the same uniforms to compare candidate moves on common
        random numbers), the target starts from the team's belief. Needs ``expected_capture``
        (the exact posterior then starts at the team's belief, so no target position is drawn
        from it and the continuation is a function of the uniforms alone)."""
        s = self.static
        rows = np.asarray(rows, dtype=np.int64)
        if not self.config.expected_capture:
            raise ValueError('SearchEnv.continue_from needs EnvConfig(expected_capture=True)')
        if rows.shape != (self.B,) or np.shape(uniforms) != (self.B, s.E):
            raise ValueError(f'continue_from: rows must be [{self.B}] and uniforms [{self.B}, {s.E}], '
                             f'got {list(rows.shape)} and {list(np.shape(uniforms))}')
        if knowledge.static.n != s.n or knowledge.static.E != s.E or knowledge.static.N != s.N:
            raise ValueError('continue_from: the knowledge is of another map or team size')
        k = Knowledge(s, knowledge.positions[rows], knowledge.delta)
        for name in Knowledge._ARRAYS:
            setattr(k, name, getattr(knowledge, name)[rows].copy())
        self.knowledge = k
        drawn = np.asarray(uniforms) < s.prior[None]
        self.truth = ~s.vulnerable[None] | np.where(k.status == UNKNOWN, drawn, k.status == PASSABLE)
        self.true_status = np.where(self.truth, PASSABLE, BLOCKED).astype(k.status.dtype)
        self.true_belief = k.belief.copy()
        self.target = np.argmax(k.belief, axis=1).astype(np.int64)   # not used: capture is expected
        self.reset_reveals = []
        self.captured = np.zeros(self.B, bool)
        self.done = k.t >= s.T
        self.capture_time = np.where(self.done, s.T, -1).astype(np.int64)
        self._cum_walk = self._true_walk_cdf() if s.motion == MOTION_RANDOM_WALK else None
        return k.observation()

    def _check_scenario(self, sc: Scenario) -> None:
        s = self.static
        for e, ok in sc.edge_passable.items():
            if not (isinstance(e, (int, np.integer)) and 0 <= e < s.E and s.vulnerable[e]):
                raise ValueError(f'scenario: edge row {e!r} is not a vulnerable edge of map {s.map_name}')
        if sc.target_start is not None and not (0 <= int(sc.target_start) < s.n):
            raise ValueError(f'scenario: target_start {sc.target_start} out of range 0..{s.n - 1}')
        if sc.episode_passable is not None and np.shape(sc.episode_passable) != (self.B, s.E):
            raise ValueError(f'scenario: episode_passable must be [{self.B}, {s.E}], got {np.shape(sc.episode_passable)}')
        if sc.episode_targets is not None:
            tg = np.asarray(sc.episode_targets)
            if tg.shape != (self.B,) or tg.min() < 0 or tg.max() >= s.n:
                raise ValueError(f'scenario: episode_targets must be {self.B} node indices in 0..{s.n - 1}')
        if sc.robot_starts is not None:
            rs = np.asarray(sc.robot_starts)
            if rs.shape != (s.N,) or rs.min() < 0 or rs.max() >= s.n:
                raise ValueError(f'scenario: robot_starts must be {s.N} node indices in 0..{s.n - 1}, got {list(rs)}')

    def _true_walk_cdf(self) -> np.ndarray:
        """``[B, n, n]`` row-wise CDF of the true Γ (the map's motion on ``truth``)."""
        return np.cumsum(transition_matrix(self.topo, self.truth), axis=2)

    def _reveal(self, active: np.ndarray) -> RevealList:
        cand = self.knowledge.reveal_candidates(active)
        bi, ei = np.nonzero(cand)
        return self.knowledge.apply_reveals(bi, ei, self.truth[bi, ei])

    # ---------------------------------------------------------------- step
    def check_actions(self, actions) -> np.ndarray:
        """Validate ``[B, N]`` action slots against the current mask; raises ValueError (one line)."""
        if self.knowledge is None:
            raise ValueError('SearchEnv.step called before reset()')
        s, k = self.static, self.knowledge
        a = np.asarray(actions)
        if a.shape != (self.B, s.N):
            raise ValueError(f'actions must have shape [B={self.B}, N={s.N}], got {list(a.shape)}')
        if a.dtype.kind not in 'iu':
            raise ValueError(f'actions must be integers, got dtype {a.dtype}')
        a = a.astype(np.int64)
        live = ~self.done
        bad = live[:, None] & ((a < 0) | (a >= s.A))
        if bad.any():
            b, i = np.argwhere(bad)[0]
            raise ValueError(f'action out of range: episode {b} robot {i} slot {a[b, i]} (valid 0..{s.A - 1})')
        mask = s.action_mask(k.status, k.positions)
        ok = np.take_along_axis(mask, np.clip(a, 0, s.A - 1)[..., None], axis=2)[..., 0]
        bad = live[:, None] & ~ok
        if bad.any():
            b, i = np.argwhere(bad)[0]
            raise ValueError(f'masked action: episode {b} robot {i} slot {a[b, i]} at node '
                             f'{k.positions[b, i]} (edge missing or not known passable)')
        return a

    def step(self, actions) -> Tuple[Obs, np.ndarray, np.ndarray, dict]:
        """Advance every unfinished episode by one move.

        Returns ``obs``, ``reward [B]`` float32 (-1 for episodes that moved, 0 otherwise),
        ``done [B]`` bool (copy), ``info`` with ``ended [B]`` (finished this step), ``captured [B]``
        (captured this step), ``capture_time [B]`` int64 (moves, T if uncaptured; -1 where not ended
        this step) and ``reveals`` (list of (episode, edge row, passable) made this step); with
        ``expected_capture`` also ``survival [B]`` (see :class:`EnvConfig`).
        """
        a = self.check_actions(actions)
        s, k = self.static, self.knowledge
        live = ~self.done
        old_pos = k.positions.copy()
        new_pos = np.take_along_axis(s.action_nodes(old_pos), a.clip(0, s.A - 1)[..., None], axis=2)[..., 0]
        new_pos = np.where(live[:, None], new_pos, old_pos)
        old_target = self.target.copy()
        self.target = np.where(live, self._move_target(), self.target)
        cap = (new_pos == self.target[:, None]).any(axis=1)
        if self.config.swap_capture:
            cap |= ((old_pos == self.target[:, None]) & (new_pos == old_target[:, None])).any(axis=1)
        cap &= live
        info = {}
        if self.config.expected_capture:
            # P(caught now | not before) = predicted posterior mass on the robots' new nodes
            pred = k._predict(self.true_belief, self.true_status)
            hit = np.zeros((self.B, s.n), bool)
            np.put_along_axis(hit, new_pos, True, axis=1)
            info['survival'] = np.where(live, 1.0 - (pred * hit).sum(axis=1), 1.0)
            post = observe_empty(pred, new_pos)
            self.true_belief = np.where(live[:, None], post, self.true_belief)
            cap[:] = False
        bi, ei = np.nonzero(k.reveal_candidates(live, new_pos))
        reveals = k.advance(new_pos, bi, ei, self.truth[bi, ei], live)   # same path as TeamKnowledge
        ended = live & (cap | (k.t >= s.T))
        if self.config.expected_capture:
            ended |= live & (self.true_belief.sum(axis=1) <= 1e-12)      # nothing left to find
        ct = np.where(ended, np.where(cap, k.t, s.T), -1).astype(np.int64)
        self.captured |= cap
        self.done |= ended
        self.capture_time = np.where(ended, ct, self.capture_time)
        reward = np.where(live, -1.0, 0.0).astype(np.float32)
        info.update(ended=ended, captured=cap, capture_time=ct, reveals=reveals)
        return k.observation(), reward, self.done.copy(), info

    def _move_target(self) -> np.ndarray:
        s = self.static
        if s.motion == MOTION_RANDOM_WALK:
            cdf = self._cum_walk[np.arange(self.B), self.target]          # [B, n]
        elif s.motion == MOTION_MATRIX:
            cdf = self._cum_matrix[self.target]
        else:
            return self.target.copy()
        u = self.rng.random(self.B)[:, None] * cdf[:, -1:]
        return np.minimum((cdf <= u).sum(axis=1), s.n - 1).astype(np.int64)
