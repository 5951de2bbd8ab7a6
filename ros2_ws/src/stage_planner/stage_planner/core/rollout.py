"""Rollouts that record what happened: every robot's node path and the target's, per episode.

* :func:`record` steps an already reset :class:`~stage_planner.core.env.SearchEnv` to the end of
  every episode and returns the paths (node ids, cut at each episode's own end);
* :func:`rollout_paths`: one episode (B = 1) of a :class:`~stage_planner.core.env.Scenario`
  (``stage-lab-demo`` compares the ROS runs with it);
* :class:`Case` / :func:`enumerate_cases` / :func:`run_cases`: "what does the policy do in each
  case": every combination of vulnerable-edge statuses x target start node, each weighted by the
  map's priors, all run together in ONE env of batch size = number of cases (``stage-rollout``).

Batched cases: :class:`~stage_planner.core.env.Scenario` gives all B episodes the same statuses and
target, so :func:`reset_cases` resets the env to case 0 and then sets each episode's true edge
statuses and target start, redoing the parts of ``SearchEnv.reset`` that depend on them (t = 0
reveals, capture at t = 0, the true random-walk kernel, ...). tests/test_rollout_cli.py checks that
right after :func:`reset_cases` every per-episode array of the env and its knowledge equals that of the
B = 1 ``env.reset(Scenario.from_ids(...))`` of the same case (so a new truth-derived attribute of
``SearchEnv.reset`` shows up there), that every batched case then plays exactly that episode
(stationary target), and that one case alone is that episode even for a moving target. A moving target's walk
is drawn from the env's one rng for the whole batch: each case shows one sample, which depends on
``seed`` and on the set of cases run together.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from topo_map.map_model import TopoMap, edge_key

from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
from stage_planner.core.observation import Obs
from stage_planner.core.policy import Policy, play_out

Edge = Tuple[int, int]


@dataclass
class Rollout:
    """Recorded episodes (node ids). ``robot_paths[b][i]``: robot i's nodes at t = 0 .. end of
    episode b (length capture_time + 1; T + 1 if uncaptured); ``target_paths[b]`` likewise."""

    robot_paths: List[List[List[int]]]
    target_paths: List[List[int]]
    capture_time: np.ndarray           # [B] int64, T if uncaptured
    captured: np.ndarray               # [B] bool


def record(env: SearchEnv, obs: Obs, policy: Policy, rng: np.random.Generator, greedy: bool = True) -> Rollout:
    """Step ``env`` (just reset; ``obs`` its observation) with ``policy`` until every episode is done."""
    pos, tgt = [env.knowledge.positions.copy()], [env.target.copy()]

    def keep(env, _live):
        pos.append(env.knowledge.positions.copy())
        tgt.append(env.target.copy())
    play_out(env, obs, policy, rng, greedy, keep)
    ids = np.asarray(env.topo.node_ids)
    P, G = ids[np.stack(pos)], ids[np.stack(tgt)]            # [steps+1, B, N], [steps+1, B]
    ends = env.capture_time.astype(np.int64) + 1
    return Rollout(robot_paths=[P[:ends[b], b].T.tolist() for b in range(env.B)],
                   target_paths=[G[:ends[b], b].tolist() for b in range(env.B)],
                   capture_time=env.capture_time.copy(), captured=env.captured.copy())


def rollout_paths(topo: TopoMap, policy: Policy, scenario: Scenario, seed: int = 0,
                  greedy: bool = True) -> Tuple[List[List[int]], int]:
    """One episode (B = 1, env seed ``seed``, policy rng ``default_rng(seed)``): node-id paths per
    robot ``[N][steps+1]`` and the capture time."""
    env = SearchEnv(topo, EnvConfig(batch_size=1, seed=seed))
    r = record(env, env.reset(scenario), policy, np.random.default_rng(seed), greedy)
    return r.robot_paths[0], int(r.capture_time[0])


# --------------------------------------------------------------------------- enumerated cases
@dataclass(frozen=True)
class Case:
    """One edge-status/target case: ``edges`` gives every vulnerable edge (sorted ids) -> passable;
    ``weight`` = prod of the edge priors (p or 1 - p) x the target's prior."""

    edges: Tuple[Tuple[Edge, bool], ...]
    target: int
    weight: float
    target_prior: float = 0.0

    @property
    def edge_status(self) -> Dict[Edge, bool]:
        return dict(self.edges)


def vulnerable_edges(topo: TopoMap) -> List[Edge]:
    return sorted(topo.vulnerable)


def prior_targets(topo: TopoMap) -> List[int]:
    """Target start nodes with prior > 0, in node-id order."""
    return sorted(v for v, p in topo.scenario.target_prior.items() if p > 0)


def count_cases(topo: TopoMap, fixed: Dict[Edge, bool], target: Optional[int] = None) -> Tuple[int, int, int]:
    """``(cases, free edges, target nodes)`` :func:`enumerate_cases` would give (without building them)."""
    free = sum(1 for e in vulnerable_edges(topo) if e not in fixed)
    nt = 1 if target is not None else len(prior_targets(topo))
    return (2 ** free) * nt, free, nt


def enumerate_cases(topo: TopoMap, fixed: Optional[Dict[Edge, bool]] = None,
                    target: Optional[int] = None) -> List[Case]:
    """Every combination of the vulnerable-edge statuses not in ``fixed`` (passable first) x every
    target start with prior > 0 (or just ``target``). ``fixed`` keys: sorted node-id pairs."""
    fixed = {edge_key(*e): bool(ok) for e, ok in (fixed or {}).items()}
    edges = vulnerable_edges(topo)
    bad = [e for e in fixed if e not in topo.vulnerable]
    if bad:
        raise ValueError(f'({bad[0][0]}, {bad[0][1]}) is not a vulnerable edge of map {topo.name}')
    free = [e for e in edges if e not in fixed]
    prior = topo.scenario.target_prior
    targets = [int(target)] if target is not None else prior_targets(topo)
    out = []
    for combo in itertools.product((True, False), repeat=len(free)):
        status = dict(fixed)
        status.update(zip(free, combo))
        w_edges = 1.0
        for e in edges:
            p = float(topo.vulnerable[e])
            w_edges *= p if status[e] else 1.0 - p
        for t in targets:
            tp = float(prior.get(t, 0.0))
            out.append(Case(tuple((e, status[e]) for e in edges), t, w_edges * tp, tp))
    return out


def reset_cases(env: SearchEnv, cases: Sequence[Case], seed: Optional[int] = None) -> Obs:
    """Reset ``env`` (batch size = ``len(cases)``) so that episode b plays ``cases[b]``."""
    if env.B != len(cases):
        raise ValueError(f'reset_cases: env batch size {env.B} != {len(cases)} cases')
    if env.config.expected_capture:
        raise ValueError('reset_cases: needs an env without expected_capture')
    topo, s = env.topo, env.static
    truth = np.ones((env.B, s.E), bool)
    for b, c in enumerate(cases):
        for (a, q), ok in c.edges:
            truth[b, topo.edge_row(a, q)] = ok
    return env.reset(Scenario(episode_passable=truth, seed=seed,
                              episode_targets=[topo.index(c.target) for c in cases]))


def run_cases(topo: TopoMap, policy: Policy, cases: Sequence[Case], seed: int = 0, greedy: bool = True,
              swap_capture: bool = False) -> Rollout:
    """All ``cases`` in one env of batch size ``len(cases)`` (env seed and policy rng from ``seed``)."""
    env = SearchEnv(topo, EnvConfig(batch_size=len(cases), seed=seed, swap_capture=swap_capture))
    obs = reset_cases(env, cases, seed)
    return record(env, obs, policy, np.random.default_rng(seed), greedy)


@dataclass
class CaseSummary:
    """Weighted mean over a set of cases: sum(w * t) / sum(w) (None when the total weight is 0)."""

    total_weight: float
    mean_capture_time: Optional[float]
    capture_rate: Optional[float]
    per_case: List[float] = field(default_factory=list)


def summarise(cases: Sequence[Case], rollout: Rollout) -> CaseSummary:
    w = np.asarray([c.weight for c in cases], np.float64)
    tot = float(w.sum())
    if tot <= 0:
        return CaseSummary(tot, None, None, w.tolist())
    return CaseSummary(tot, float((w * rollout.capture_time).sum() / tot),
                       float((w * rollout.captured).sum() / tot), w.tolist())
