"""Configuration of one per-robot STAGE planner node (:class:`PlannerConfig`).

Read from ROS parameters (``--ros-args --params-file config/planner.yaml``), validated at start-up
by :func:`validate` / :func:`load_context`, and logged. Every problem raises :class:`ConfigError`
whose ``str`` is ONE line naming the parameter and what is wrong (the node prints it and exits 2).
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, fields
from typing import Any, Dict

from topo_map.loader import MapError, ScenarioOverrides, load_map

from stage_planner.registry import BASELINE_PREFIX, PolicySpecError, resolve

TIMINGS = ('lockstep', 'async')
GOAL_BACKENDS = ('pose_topic', 'navigate_to_pose')   # the latter needs nav2_msgs (planner_node)


class ConfigError(ValueError):
    """A bad parameter value. ``str(err)`` is a single line."""


@dataclass(frozen=True)
class PlannerConfig:
    """Parameters of one planner (one robot). Times are wall-clock seconds."""

    robot: str = ''                    # this robot's name in the map's scenario (namespace /<robot>)
    map: str = 'simple_case'           # shipped map name or path to a map YAML
    policy: str = 'baseline:optimistic'  # checkpoint path (.pt) or 'baseline:<name>'
    num_robots: int = 0                # team-size override (ScenarioOverrides); 0 = as in the map
    horizon: int = 0                   # horizon override; 0 = as in the map
    goal_backend: str = 'pose_topic'   # 'pose_topic': PoseStamped on /<robot>/goal_pose; 'navigate_to_pose': Nav2 action
    arrival_radius: float = 0.0        # metres; 0 = the map's arrival_radius
    timing: str = 'lockstep'           # 'lockstep': decide step t+1 once every live teammate reached t; 'async'
    teammate_timeout_s: float = 30.0   # a teammate silent this long counts as gone
    nav_timeout_s: float = 20.0        # watchdog: no progress this long -> resend goal, then report blocked
    progress_epsilon: float = 0.05     # metres of approach toward the goal that count as progress
    probe_timeout_s: float = 2.0       # max wait for the edge probe at a node; also for the reveals at a node a teammate just announced (from its announcement)
    startup_wait_s: float = 3.0        # max wait at start-up for teammates' states and reveals (ends early once all are heard)
    async_stay_s: float = 1.0          # async timing only: how long a 'stay' action lasts
    decision_period_s: float = 0.05    # period of the timer that checks timeouts and pending decisions
    state_period_s: float = 1.0        # RobotState heartbeat period (liveness for teammates)
    odom_max_factor: float = 3.0       # odometry farther than this x max edge length from every node is ignored
    warn_throttle_s: float = 2.0       # repeated warnings of one kind are printed at most this often
    seed: int = 0                      # policy RNG seed (greedy policies ignore it)
    state_file: str = ''               # own progress record for restarts; '' = $ROS_HOME/stage_planner/<robot>.json
    resume_max_age_s: float = 600.0    # a record older than this (or of a finished mission) is ignored

    def as_dict(self) -> Dict[str, Any]:
        return dataclasses.asdict(self)

    def log_line(self) -> str:
        return 'planner config: ' + ', '.join(f'{k}={v!r}' for k, v in self.as_dict().items())


def field_defaults() -> Dict[str, Any]:
    """name -> default, in declaration order (the ROS node declares one parameter per field)."""
    return {f.name: f.default for f in fields(PlannerConfig)}


def from_mapping(values: Dict[str, Any]) -> PlannerConfig:
    """Build a config from raw parameter values, coercing ints to floats where a float is wanted.

    Raises :class:`ConfigError` for unknown names or values of the wrong type."""
    defaults = field_defaults()
    kw = {}
    for name, raw in values.items():
        if name not in defaults:
            raise ConfigError(f'parameter {name}: unknown parameter (known: {", ".join(defaults)})')
        want = type(defaults[name])
        if raw is None:
            continue
        if want is float and isinstance(raw, int) and not isinstance(raw, bool):
            raw = float(raw)
        if isinstance(raw, bool) or not isinstance(raw, want):
            raise ConfigError(f'parameter {name}: must be {want.__name__}, got {type(raw).__name__} {raw!r}')
        kw[name] = raw
    return validate(PlannerConfig(**kw))


def validate(cfg: PlannerConfig) -> PlannerConfig:
    """Checks that need no map or checkpoint. Raises :class:`ConfigError`."""
    if not cfg.robot:
        raise ConfigError('parameter robot: must name this robot (e.g. robot1)')
    if cfg.timing not in TIMINGS:
        raise ConfigError(f'parameter timing: must be one of {", ".join(TIMINGS)}, got {cfg.timing!r}')
    if cfg.goal_backend not in GOAL_BACKENDS:
        raise ConfigError(f'parameter goal_backend: must be one of {", ".join(GOAL_BACKENDS)}, '
                          f'got {cfg.goal_backend!r}')
    for name in ('teammate_timeout_s', 'nav_timeout_s', 'probe_timeout_s', 'decision_period_s', 'async_stay_s',
                 'state_period_s', 'odom_max_factor', 'warn_throttle_s', 'progress_epsilon'):
        v = getattr(cfg, name)
        if not math.isfinite(v) or v <= 0:
            raise ConfigError(f'parameter {name}: must be a finite number > 0, got {v}')
    for name in ('startup_wait_s', 'arrival_radius', 'resume_max_age_s'):
        v = getattr(cfg, name)
        if not math.isfinite(v) or v < 0:
            raise ConfigError(f'parameter {name}: must be a finite number >= 0, got {v}')
    for name in ('num_robots', 'horizon'):
        if getattr(cfg, name) < 0:
            raise ConfigError(f'parameter {name}: must be >= 0 (0 = as in the map), got {getattr(cfg, name)}')
    if not cfg.policy:
        raise ConfigError("parameter policy: must be a checkpoint path or 'baseline:<name>'")
    if not cfg.policy.startswith(BASELINE_PREFIX) and not os.path.isfile(cfg.policy):
        raise ConfigError(f'parameter policy: no such checkpoint file {cfg.policy!r}')
    return cfg


def load_map_for(cfg: PlannerConfig):
    """The map with the config's scenario overrides. Raises :class:`ConfigError` (one line)."""
    ov = ScenarioOverrides(num_robots=cfg.num_robots or None, horizon=cfg.horizon or None)
    try:
        topo = load_map(cfg.map, ov if ov.any() else None)
    except MapError as e:
        raise ConfigError(f'parameter map: {e}') from None
    if cfg.robot not in topo.robot_names:
        raise ConfigError(f'parameter robot: unknown robot {cfg.robot!r} '
                          f'(map {topo.name} has {", ".join(topo.robot_names)})')
    return topo


def arrival_radius_for(cfg: PlannerConfig, topo) -> float:
    return cfg.arrival_radius if cfg.arrival_radius > 0 else float(topo.arrival_radius)


def load_policy_spec(spec: str, topo):
    """The policy ``spec`` names (:func:`stage_planner.registry.resolve`). Raises :class:`ConfigError`."""
    try:
        return resolve(spec, topo)
    except PolicySpecError as e:
        raise ConfigError(f'parameter policy: {e}') from None
