"""The planner node's parameters: one table of names, types, descriptions and ranges
(:data:`PARAMETERS`); their defaults live in ``config/planner.yaml`` (installed to
``share/stage_planner/config``) and nowhere else.

The node declares one typed ROS parameter per entry (``ParameterDescriptor`` with the description
and range built here), the launch files and ``stage-bringup`` start from the same YAML, and the
generated parameter table in ``docs/ros_interface.md`` is printed from this table and that YAML.
:class:`PlannerConfig` is the validated value of all of them. Every problem raises
:class:`ConfigError` whose ``str`` is ONE line naming the parameter and what is wrong.

Times are seconds of the node's clock: simulated seconds under ``use_sim_time``.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from typing import Any, Dict, Iterable, Optional, Tuple

import yaml

from stage_msgs_py.codec import MISSION_RE

from stage_planner.core.policy import BASELINE_PREFIX
from stage_planner.core.resources import PolicyNotFound, checkpoint_path, package_config

DEFAULTS_FILE = 'planner.yaml'
TIMINGS = ('lockstep', 'async')
GOAL_BACKENDS = ('pose_topic', 'navigate_to_pose')   # the latter needs nav2_msgs (planner_node)


class ConfigError(ValueError):
    """A bad parameter value. ``str(err)`` is a single line."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its type, what it means, which values it takes, and whether it may change live."""

    name: str
    type: type                         # str, int, float or bool
    description: str
    low: Optional[float] = None        # smallest allowed value (numbers)
    low_open: bool = False             # the value must be > low (not >= low)
    choices: Tuple[str, ...] = ()      # allowed strings (empty: any)
    live: bool = False                 # may be changed by set_parameters while running; else read at start-up

    def constraint(self) -> str:
        """The allowed values in words ('' when any value of the type is allowed)."""
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.low is not None:
            return f'{">" if self.low_open else ">="} {self.low:g}'
        return ''

    def typed(self, value: Any) -> Any:
        """``value`` coerced to the type (an int is accepted for a float); no range check."""
        if self.type is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, bool) != (self.type is bool) or not isinstance(value, self.type):
            raise ConfigError(f'parameter {self.name}: must be {self.type.__name__}, '
                              f'got {type(value).__name__} {value!r}')
        return value

    def check(self, value: Any) -> Any:
        """``value`` coerced to the type and checked against the range/choices. Raises :class:`ConfigError`."""
        value = self.typed(value)
        if self.choices and value not in self.choices:
            raise ConfigError(f'parameter {self.name}: must be one of {", ".join(self.choices)}, got {value!r}')
        if self.low is not None:
            ok = math.isfinite(value) and (value > self.low if self.low_open else value >= self.low)
            if not ok:
                kind = 'a finite number' if self.type is float else 'an integer'
                raise ConfigError(f'parameter {self.name}: must be {kind} {self.constraint()}, got {value}')
        return value


_P = ParamSpec
PARAMETERS: Tuple[ParamSpec, ...] = (
    _P('robot', str, "this robot's name in the map's scenario (namespace /<robot>); required"),
    _P('map', str, 'shipped map name or path to a map YAML'),
    _P('policy', str, "checkpoint: a .pt path or a shipped policy name relative to the policies directory "
                      "(lab_demo/seed0; any working directory); or 'baseline:<name>'"),
    _P('lookahead_samples', int, 'rollout lookahead over the policy (planners/lookahead.py): at most this many '
       'graphs per candidate move at each decision (every outcome of the unknown edges when there are at '
       'most this many, else this many prior draws); 0 = off. Each decision then simulates (valid moves x graphs) '
       'continuations of up to T policy steps and blocks the node meanwhile (about a second with a learned '
       'policy on a 2-core machine: measured latencies in results/learner_trials/README.md)', low=0),
    _P('passable_prob', float, 'prior passability of every vulnerable edge (at most 1); < 0 = as in the map'),
    _P('num_robots', int, 'team-size override; 0 = as in the map', low=0),
    _P('horizon', int, 'horizon override; 0 = as in the map', low=0),
    _P('goal_backend', str, "'pose_topic': PoseStamped on /<robot>/goal_pose; 'navigate_to_pose': Nav2 action",
       choices=GOAL_BACKENDS),
    _P('arrival_radius', float, "metres; 0 = the map's arrival_radius", low=0),
    _P('timing', str, "'lockstep': decide step t+1 once every live teammate reached t; 'async': decide on arrival",
       choices=TIMINGS),
    _P('teammate_timeout_s', float, 'a teammate silent this long counts as gone', low=0, low_open=True, live=True),
    _P('nav_timeout_s', float, 'watchdog: no progress this long -> resend goal, then report blocked',
       low=0, low_open=True, live=True),
    _P('progress_epsilon', float, 'metres of approach toward the goal that count as progress',
       low=0, low_open=True, live=True),
    _P('probe_timeout_s', float, 'max wait for the edge probe at a node; also for the reveals at a node a '
       'teammate just announced (from its announcement)', low=0, low_open=True, live=True),
    _P('startup_wait_s', float, "max wait at start-up for teammates' states and reveals (ends early once all "
       'are heard)', low=0),
    _P('async_stay_s', float, "async timing only: how long a 'stay' action lasts", low=0, low_open=True),
    _P('decision_period_s', float, 'period of the timer that checks timeouts and pending decisions',
       low=0, low_open=True),
    _P('state_period_s', float, 'RobotState heartbeat period (liveness for teammates)', low=0, low_open=True),
    _P('odom_max_factor', float, 'odometry farther than this x max edge length from every node is ignored',
       low=0, low_open=True),
    _P('max_speed', float, "the robot's top speed (m/s of the node clock): a pose farther from the last accepted "
       'one than max_speed x elapsed + arrival_radius is ignored', low=0, low_open=True),
    _P('warn_throttle_s', float, 'repeated warnings of one kind are printed at most this often',
       low=0, low_open=True, live=True),
    _P('seed', int, 'policy RNG seed (greedy policies ignore it)'),
    _P('state_file', str, "own progress record for restarts; '' = $ROS_HOME/stage_planner/<robot>.json"),
    _P('resume_max_age_s', float, 'a record older than this (or of a finished mission) is ignored', low=0),
    _P('mission_id', str, "this mission's id, carried by every STAGE message: messages of another mission are "
       "ignored, and the planner refuses to start beside one ('' = unscoped: accept every message)"),
    _P('autostart', bool, 'configure and activate at start-up; false: stay unconfigured until a lifecycle '
       'manager (e.g. stage-lifecycle) drives the transitions'),
)
SPECS: Dict[str, ParamSpec] = {p.name: p for p in PARAMETERS}


def read_defaults(path: Optional[str] = None) -> Dict[str, Any]:
    """name -> default from ``planner.yaml`` (``/**: ros__parameters``), in :data:`PARAMETERS` order.

    The file must give every parameter exactly once, with a value of its type."""
    path = path or package_config(DEFAULTS_FILE)
    try:
        with open(path) as f:
            doc = yaml.safe_load(f)
        values = doc['/**']['ros__parameters']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as e:
        raise ConfigError(f'{path}: not a planner parameters file ({type(e).__name__}: '
                          f'{str(e).splitlines()[0] if str(e) else ""})') from None
    unknown = sorted(set(values) - set(SPECS))
    missing = [p.name for p in PARAMETERS if p.name not in values]
    if unknown or missing:
        raise ConfigError(f'{path}: ' + '; '.join(
            ([f'unknown parameter(s) {", ".join(unknown)}'] if unknown else [])
            + ([f'missing parameter(s) {", ".join(missing)}'] if missing else [])))
    try:
        return {p.name: p.typed(values[p.name]) for p in PARAMETERS}
    except ConfigError as e:
        raise ConfigError(f'{path}: {e}') from None


def _as_dict(self) -> Dict[str, Any]:
    return dataclasses.asdict(self)


def _log_line(self) -> str:
    return 'planner config: ' + ', '.join(f'{k}={v!r}' for k, v in self.as_dict().items())


DEFAULTS = read_defaults()
PlannerConfig = dataclasses.make_dataclass(
    'PlannerConfig',
    [(p.name, p.type, dataclasses.field(default=DEFAULTS[p.name], metadata={'spec': p})) for p in PARAMETERS],
    frozen=True, namespace={'as_dict': _as_dict, 'log_line': _log_line,
                            '__doc__': 'Parameters of one planner (one robot); fields and meaning: '
                                       ':data:`PARAMETERS`, defaults: ``config/planner.yaml``.'},
    module=__name__)


def arrival_radius_for(cfg: 'PlannerConfig', topo) -> float:
    """The arrival radius in metres: the parameter, or the map's when it is 0."""
    return cfg.arrival_radius if cfg.arrival_radius > 0 else float(topo.arrival_radius)


def unknown_names(names: Iterable[str]) -> None:
    """Raise :class:`ConfigError` for the first name that is not a planner parameter (with a hint)."""
    for name in names:
        if name not in SPECS:
            close = difflib.get_close_matches(name, list(SPECS), n=1)
            hint = f' (did you mean {close[0]}?)' if close else f' (known: {", ".join(SPECS)})'
            raise ConfigError(f'parameter {name}: unknown parameter{hint}')


def from_mapping(values: Dict[str, Any], base: Optional['PlannerConfig'] = None) -> 'PlannerConfig':
    """``base`` (default: the YAML defaults) with ``values`` applied, type-checked and validated.

    Raises :class:`ConfigError` for unknown names or values of the wrong type or range."""
    unknown_names(values)
    kw = {name: SPECS[name].check(raw) for name, raw in values.items() if raw is not None}
    return validate(dataclasses.replace(base, **kw) if base is not None else PlannerConfig(**kw))


def validate(cfg: 'PlannerConfig') -> 'PlannerConfig':
    """Every parameter's type and range, and the checks that need no map or checkpoint."""
    for p in PARAMETERS:
        p.check(getattr(cfg, p.name))
    if not cfg.robot:
        raise ConfigError('parameter robot: must name this robot (e.g. robot1)')
    if not cfg.passable_prob <= 1.0:
        raise ConfigError(f'parameter passable_prob: must be <= 1 (< 0 = as in the map), got {cfg.passable_prob}')
    if not MISSION_RE.match(cfg.mission_id):
        raise ConfigError(f'parameter mission_id: must be at most 64 characters of [A-Za-z0-9_.:-], got {cfg.mission_id!r}')
    if not cfg.policy:
        raise ConfigError("parameter policy: must be a checkpoint path or 'baseline:<name>'")
    if not cfg.policy.startswith(BASELINE_PREFIX):
        try:
            checkpoint_path(cfg.policy)
        except PolicyNotFound as e:
            raise ConfigError(f'parameter policy: {e}') from None
    return cfg
