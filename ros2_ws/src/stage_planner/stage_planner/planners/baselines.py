"""Rule-based baseline policies (deterministic given the observation).

Both planners replan every step from the shared knowledge in :class:`~stage_planner.core.observation.Obs`:
1. goal assignment: score(i, v) = belief(v) / (1 + d_i(v)) with d the planner's hop distance from
   robot i; robots are assigned greedily (best remaining (robot, node) pair first), one goal per
   robot and different goals while nodes with positive score remain (then the remaining robots
   share their own best node); no reachable belief mass at all -> stay;
2. move: the valid action slot whose node is closest to the goal under the same distance
   (ties -> lowest slot, so stay wins when nothing is closer).

* ``OptimisticPlanner``: unknown vulnerable edges assumed passable (``obs.dist_opt``). The first edge
  of an optimistic path is never UNKNOWN: the reveal rule has shown every edge at the robot's node
  (after each move and at t = 0), so it is PASSABLE and the move is valid. If reveals were late (the
  ROS node), the action mask still forbids the unknown edge and the robot takes the best valid slot.
* ``ConservativePlanner``: unknown vulnerable edges assumed blocked (``obs.dist``, hops on G_t):
  it never plans through an unknown edge.
"""
from __future__ import annotations

from typing import Callable, Dict

import numpy as np

from stage_planner.core.observation import Obs
from stage_planner.core.policy import Policy, RandomPolicy


def assign_goals(belief: np.ndarray, d_robot: np.ndarray) -> np.ndarray:
    """Greedy goal assignment. ``belief [B, n]``, ``d_robot [B, N, n]`` -> goals ``[B, N]`` (-1 = none)."""
    B, N, n = d_robot.shape
    score = np.where(np.isfinite(d_robot), belief[:, None, :] / (1.0 + d_robot), 0.0)   # [B, N, n]
    goals = np.full((B, N), -1, np.int64)
    free = np.ones((B, N), bool)
    bidx = np.arange(B)
    for _ in range(N):
        s = np.where(free[:, :, None], score, -1.0).reshape(B, -1)
        k = np.argmax(s, axis=1)
        best = s[bidx, k]
        i, v = k // n, k % n
        ok = best > 0
        goals[bidx[ok], i[ok]] = v[ok]
        free[bidx, i] = False
        score[bidx[ok], :, v[ok]] = 0.0                          # distinct goals
    # fewer positive-mass nodes than robots: the rest share their own best node (idle robots waste time)
    best = np.argmax(np.where(np.isfinite(d_robot), belief[:, None, :] / (1.0 + d_robot), 0.0), axis=2)
    has = np.take_along_axis(belief[:, None, :].repeat(N, 1), best[..., None], axis=2)[..., 0] > 0
    has &= np.isfinite(np.take_along_axis(d_robot, best[..., None], axis=2)[..., 0])
    return np.where((goals < 0) & has, best, goals)


def step_towards(obs: Obs, dist: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """``[B, N]`` slot minimising ``dist[b, goal, node]`` over valid slots; -1 goals stay."""
    B, N, A = obs.action_nodes.shape
    g = np.where(goals < 0, obs.positions, goals)
    rows = dist[np.arange(B)[:, None], g]                       # [B, N, n] distances to the goal
    d = np.take_along_axis(rows, obs.action_nodes, axis=2)      # [B, N, A]
    d = np.where(obs.action_mask, d, np.inf)
    best = np.argmin(d, axis=2)
    return np.where(np.isfinite(d.min(axis=2)), best, 0).astype(np.int64)


class _GoalPlanner:
    name = ''

    def _dist(self, obs: Obs) -> np.ndarray:
        raise NotImplementedError

    def goals(self, obs: Obs) -> np.ndarray:
        """``[B, N]`` the goal node of each robot this step (-1 = stay)."""
        d = self._dist(obs)
        return assign_goals(obs.belief, d[np.arange(obs.B)[:, None], obs.positions])

    def act(self, obs: Obs, rng: np.random.Generator = None, greedy: bool = True) -> np.ndarray:
        return step_towards(obs, self._dist(obs), self.goals(obs))


class OptimisticPlanner(_GoalPlanner):
    """Unknown vulnerable edges assumed passable."""

    name = 'optimistic'

    def _dist(self, obs: Obs) -> np.ndarray:
        return obs.dist_opt


class ConservativePlanner(_GoalPlanner):
    """Unknown vulnerable edges assumed blocked (plans on G_t only)."""

    name = 'conservative'

    def _dist(self, obs: Obs) -> np.ndarray:
        return obs.dist


BASELINES: Dict[str, Callable[[], Policy]] = {
    'optimistic': OptimisticPlanner,
    'conservative': ConservativePlanner,
    'random': RandomPolicy,
}
