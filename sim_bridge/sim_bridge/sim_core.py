"""Pure core of the headless STAGE simulator (no rclpy; :mod:`sim_bridge.sim_node` is the adapter).

* Ground truth: a :class:`SimScenario` (true status of vulnerable edges, optional extra blocked
  non-vulnerable edges, target start, seed) -- from YAML (:func:`load_scenario`), unspecified parts
  drawn from the map's priors with the seed by the SAME code as training
  (:class:`stage_planner.core.env.SearchEnv`, B = 1).
* Robots drive in a straight line from their last node toward their latest goal at ``speed`` m/s
  (simulated time), never across a blocked edge: a goal across a blocked edge leaves the robot at
  the start of the edge (so the planner's watchdog fires). A goal that is neither the robot's node
  nor a map neighbour of it is refused with a warning.
* Odometry: the pose in the map frame (odom == map, documented simplification), optional Gaussian
  noise. Edge probe: the true status of every vulnerable edge at the robot's node -- at a node by the
  planners' rule, i.e. also once within the map's arrival_radius of its goal (:meth:`SimCore.probe_node`),
  so the probe goes out no later than the odometry that makes the planner declare the arrival.
* Team steps: when every live robot has reported (RobotState) reaching step t+1, the environment is
  stepped with the joint action those nodes imply: the target moves per its model with the env's
  RNG and capture is decided exactly as in :mod:`stage_planner.core.env`, so for the same scenario and
  seed the node sequence equals the pure rollout's. Capture -> TargetFound + MissionStatus.
* Health (:meth:`SimCore.health`, published on ``/diagnostics`` by the node): the real-time factor
  (simulated / wall seconds) and tick rate since the previous report, and robots counted gone.
* A clock that waits for the planners (:meth:`SimCore.hold_for`): every RobotState carries its
  planner's clock. While a live robot's newest one is more than the lag bound behind the sim clock
  (``max_planner_lag_s``, at least ``PLANNER_LAG_TICKS`` ticks of simulated time), the node holds
  the clock, so a planner (or the sim's own subscription) that is short of CPU slows the mission
  instead of falling behind it: its heartbeats, which run on the clock, stop flooding the team, and
  no timeout of the team fires for time it did not see. A planner whose states stop coming for
  ``HOLD_LIMIT_WALL_S`` wall seconds (counted in ticks) is silent, not slow: the clock stops
  waiting for it, and ``robot_timeout_s`` counts it gone as before.
* Time: every ``now`` is a reading of the sim clock (simulated seconds since the sim started; the
  node advances it ``time_scale`` x wall time and publishes it on ``/clock``), so message stamps and
  ``robot_timeout_s`` are in the clock the planners run on under ``use_sim_time``. Only
  :meth:`SimCore.health` takes wall seconds (the real-time factor is simulated per wall second).
  Every episode-log record carries ``sim_time`` (simulated seconds of the mission, the sum of the
  ``advance`` dts while it runs), ``clock`` (the ``now`` it was made at) and ``wall_time``
  (``wall_clock()`` then).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
import yaml

from stage_msgs_py.codec import MISSION_RE, EdgeStatus as EdgeMsg, MissionStatus, RobotState, TargetFound
from stage_msgs_py.health import WARN, Health, summarize
from topo_map.edge_status import EdgeStatus
from stage_planner.core.env import EnvConfig, Scenario, SearchEnv   # torch-free: the environment only


SLOW_TICK_FRACTION = 0.5   # ticking below this fraction of odom_rate_hz: the sim is short of CPU
# the lag bound is at least this many ticks of simulated time: a planner on the clock is up to a
# tick behind by construction, plus its heartbeat period
PLANNER_LAG_TICKS = 3
# a planner whose states stop coming for this long (wall; counted in ticks at odom_rate_hz, so a
# starved sim ticking slower waits longer) is silent (stopped, killed), not slow
HOLD_LIMIT_WALL_S = 5.0


class ScenarioError(ValueError):
    """A bad scenario or sim parameter. ``str(err)`` is one line."""


@dataclass(frozen=True)
class SimConfig:
    """Parameters of the sim bridge (ROS parameters of sim_node; logged at start)."""

    map: str = 'simple_case'       # shipped map name or path
    scenario: str = ''             # scenario YAML path ('' = everything drawn from the priors)
    seed: int = -1                 # episode seed; -1 = the scenario's seed (default 0)
    passable_prob: float = -1.0    # prior passability of every vulnerable edge; < 0 = as in the map
    num_robots: int = 0            # team-size override; 0 = as in the map
    horizon: int = 0               # horizon override; 0 = as in the map
    speed: float = 1.0             # robot speed, m/s of simulated time
    time_scale: float = 1.0        # simulated seconds per wall second
    odom_rate_hz: float = 20.0     # odometry publish rate (wall)
    odom_noise_std: float = 0.0    # Gaussian noise (m) on published x, y
    probe_period_s: float = 0.5    # re-publish the edge probe this often (wall) while a robot is at a node
    robot_timeout_s: float = 30.0  # a robot silent this long (sim clock seconds) is counted gone (it stays put in the env)
    max_planner_lag_s: float = 5.0  # hold the clock while a live planner's newest RobotState is stamped more than this
                                    # (sim seconds, at least PLANNER_LAG_TICKS ticks) behind it; 0 = never hold
    out_dir: str = ''              # episode log (episode.jsonl) and rosbag2 (bag/) here; '' = none
    record_bag: bool = True        # write the MCAP bag into out_dir
    mission_period_s: float = 1.0  # MissionStatus heartbeat (wall)
    mission_id: str = ''           # this mission's id, carried by every message it publishes ('' = unscoped)
    team_wait_s: float = 10.0      # wall seconds the clock may stay at 0 until every robot's planner is connected
                                   # (its goal_pose publisher matched): no simulated time passes during discovery; 0 = start at once
    team_settle_s: float = 1.0     # wall seconds the clock still waits once every planner is matched (not with team_wait_s 0):
                                   # another mission's latched MissionStatus / RobotState, which may arrive after its planners'
                                   # publishers were discovered, refuses the start in this window instead of being ignored after it

    def log_line(self) -> str:
        return 'sim config: ' + ', '.join(f'{k}={v!r}' for k, v in dataclasses.asdict(self).items())


def validate_config(cfg: SimConfig) -> SimConfig:
    for name in ('speed', 'time_scale', 'odom_rate_hz', 'probe_period_s', 'robot_timeout_s', 'mission_period_s'):
        v = getattr(cfg, name)
        if not math.isfinite(v) or v <= 0:
            raise ScenarioError(f'parameter {name}: must be a finite number > 0, got {v}')
    if not MISSION_RE.match(cfg.mission_id):
        raise ScenarioError(f'parameter mission_id: must be at most 64 characters of [A-Za-z0-9_.:-], got {cfg.mission_id!r}')
    for name in ('team_wait_s', 'team_settle_s'):
        v = getattr(cfg, name)
        if not math.isfinite(v) or v < 0:
            raise ScenarioError(f'parameter {name}: must be a finite number >= 0, got {v}')
    if not math.isfinite(cfg.max_planner_lag_s) or cfg.max_planner_lag_s < 0:
        raise ScenarioError(f'parameter max_planner_lag_s: must be a finite number >= 0 (0 = never hold the clock), '
                            f'got {cfg.max_planner_lag_s}')
    if not math.isfinite(cfg.odom_noise_std) or cfg.odom_noise_std < 0:
        raise ScenarioError(f'parameter odom_noise_std: must be >= 0, got {cfg.odom_noise_std}')
    if cfg.num_robots < 0 or cfg.horizon < 0:
        raise ScenarioError('parameters num_robots / horizon: must be >= 0 (0 = as in the map)')
    if not cfg.passable_prob <= 1.0:
        raise ScenarioError(f'parameter passable_prob: must be <= 1 (< 0 = as in the map), got {cfg.passable_prob}')
    return cfg


@dataclass
class SimScenario:
    """Ground truth of one episode (dense indices). ``edge_passable``: vulnerable edge row -> truth
    (others sampled); ``blocked_extra``: non-vulnerable edge rows blocked in the sim only."""

    edge_passable: Dict[int, bool] = field(default_factory=dict)
    blocked_extra: Tuple[int, ...] = ()
    target_start: Optional[int] = None
    seed: int = 0


def load_scenario(path: str, topo) -> SimScenario:
    """Read a scenario YAML (format in sim_bridge/config/*.yaml). Raises :class:`ScenarioError`."""
    if not path:
        return SimScenario()
    try:
        with open(path, 'r', encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except OSError as e:
        raise ScenarioError(f'{path}: cannot read scenario: {e.strerror}') from None
    except yaml.YAMLError:
        raise ScenarioError(f'{path}: scenario is not valid YAML') from None
    return scenario_from_dict(data or {}, topo, path)


def scenario_from_dict(data, topo, src: str = '<scenario>') -> SimScenario:
    if not isinstance(data, dict):
        raise ScenarioError(f'{src}: scenario must be a mapping')
    extra = set(data) - {'map', 'seed', 'edges', 'target_start'}
    if extra:
        raise ScenarioError(f'{src}: unknown scenario field(s) {", ".join(sorted(extra))}')
    if 'map' in data and data['map'] not in (topo.name, topo.source):
        raise ScenarioError(f'{src}: scenario is for map {data["map"]!r}, not {topo.name!r}')
    seed = data.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f'{src}: seed must be an integer >= 0, got {seed!r}')
    vul = topo.vulnerable_mask()
    passable, extra_blocked = {}, []
    for i, e in enumerate(data.get('edges', []) or []):
        if not isinstance(e, dict) or set(e) != {'edge', 'passable'} or not isinstance(e['passable'], bool):
            raise ScenarioError(f'{src}: edges[{i}] must be {{edge: [a, b], passable: true|false}}, got {e!r}')
        ab = e['edge']
        if not (isinstance(ab, list) and len(ab) == 2 and all(isinstance(v, int) and topo.has_node(v) for v in ab)):
            raise ScenarioError(f'{src}: edges[{i}].edge {ab!r} must be two node ids of map {topo.name}')
        k = topo.edge_row(ab[0], ab[1])
        if k is None:
            raise ScenarioError(f'{src}: edges[{i}]: {ab} is not an edge of map {topo.name}')
        if vul[k]:
            passable[k] = e['passable']
        elif not e['passable']:
            extra_blocked.append(k)
    target = data.get('target_start')
    if target is not None:
        if isinstance(target, bool) or not isinstance(target, int) or not topo.has_node(target):
            raise ScenarioError(f'{src}: target_start {target!r} is not a node of map {topo.name}')
        target = topo.index(target)
    return SimScenario(passable, tuple(extra_blocked), target, seed)


@dataclass
class SimRobot:
    name: str
    x: float
    y: float
    yaw: float
    node: int                        # last node reached (dense)
    goal: int                        # latest goal (dense)
    at_node: bool = True
    blocked: bool = False            # goal across a blocked edge: waiting at the edge start
    reported: Dict[int, int] = field(default_factory=dict)   # step -> node from RobotState
    heard: float = -math.inf
    alive: bool = True
    stamp: float = -math.inf         # newest planner clock its RobotStates carried (sim seconds)
    heard_tick: int = -1             # SimCore.ticks at its last RobotState (-1: none yet)


class SimCore:
    """The simulated world. Every ``now`` is sim clock seconds, ``advance`` takes simulated seconds,
    :meth:`health` wall seconds; ``wall_clock`` (wall seconds) only stamps the episode log."""

    def __init__(self, topo, scenario: SimScenario, cfg: SimConfig, now: float = 0.0,
                 wall_clock: Callable[[], float] = time.time):
        self.topo, self.cfg, self.scenario = topo, cfg, scenario
        self.wall_clock = wall_clock
        seed = cfg.seed if cfg.seed >= 0 else scenario.seed
        self.env = SearchEnv(topo, EnvConfig(batch_size=1, seed=seed))
        self.env.reset(Scenario(edge_passable=dict(scenario.edge_passable), target_start=scenario.target_start,
                                seed=seed))
        self.static = self.env.static
        self.truth = self.env.truth[0].copy()                      # [E] bool (env truth)
        self.physical = self.truth.copy()                          # [E] what robots can drive
        self.physical[list(scenario.blocked_extra)] = False
        self.pos = topo.positions()
        self.names = list(topo.robot_names)
        self.robots: Dict[str, SimRobot] = {}
        for name, v in zip(self.names, topo.robot_start_indices()):
            self.robots[name] = SimRobot(name, float(self.pos[v, 0]), float(self.pos[v, 1]), 0.0, v, v)
            self.robots[name].reported[0] = v
            self.robots[name].heard = now
        self.rng = np.random.default_rng(seed + 1)                 # odometry noise only
        self.state = 'captured' if self.env.captured[0] else 'running'
        self.capture_time: Optional[int] = 0 if self.state == 'captured' else None
        self.captor: Optional[str] = None
        if self.state == 'captured':
            self.captor = self._captor()
        self.sim_time = 0.0                                        # simulated seconds advanced (sum of dts)
        self.ticks = 0                                             # advance() calls
        self.held_ticks = 0                                        # ticks that hold_for() held the clock at
        self._health_mark = (wall_clock(), 0.0, 0, 0)              # (wall, sim_time, ticks, held) at the last health()
        self.log: List[dict] = [self._log_record([], now, start=True)]
        self.t = 0

    # ---------------------------------------------------------------- helpers
    def nid(self, v: int) -> int:
        return int(self.topo.node_ids[v])

    @property
    def target(self) -> int:
        return int(self.env.target[0])

    def _captor(self) -> str:
        pos = self.env.knowledge.positions[0]
        for name, v in zip(self.names, pos):
            if int(v) == self.target:
                return name
        return self.names[0]

    def _log_record(self, reveals, now: float, start=False) -> dict:
        k = self.env.knowledge
        rec = {'step': int(k.t[0]), 'robots': {n: self.nid(int(v)) for n, v in zip(self.names, k.positions[0])},
               'target': self.nid(self.target),
               'reveals': [[self.nid(int(self.static.pairs[e, 0])), self.nid(int(self.static.pairs[e, 1])), bool(ok)]
                           for _, e, ok in reveals],
               'captured': self.state == 'captured',
               'sim_time': round(self.sim_time, 6), 'clock': round(float(now), 6),
               'wall_time': round(float(self.wall_clock()), 6)}
        if start:
            rec['truth'] = {f'{self.nid(int(a))}-{self.nid(int(b))}': bool(self.physical[k_])
                            for k_, (a, b) in enumerate(self.static.pairs)
                            if self.static.vulnerable[k_] or not self.physical[k_]}
        return rec

    # ---------------------------------------------------------------- goals & motion
    def set_goal(self, robot: str, x: float, y: float) -> Optional[str]:
        """A goal pose for ``robot``; returns a one-line warning if refused (state unchanged)."""
        r = self.robots.get(robot)
        if r is None:
            return f'goal for unknown robot {robot!r}'
        if not (math.isfinite(x) and math.isfinite(y)):
            return f'{robot}: goal pose is not finite'
        d = np.hypot(self.pos[:, 0] - x, self.pos[:, 1] - y)
        g = int(np.argmin(d))
        if d[g] > self.topo.arrival_radius:
            return f'{robot}: goal ({x:.2f}, {y:.2f}) is not at a map node'
        gx, gy = self.pos[r.goal]
        if r.goal != r.node and math.hypot(gx - r.x, gy - r.y) <= self.topo.arrival_radius:
            r.node = r.goal   # the planner saw the arrival (within arrival_radius) before we snapped
        k = None if g == r.node else self.static.edge_row(r.node, g)
        if g != r.node and k is None:
            return f'{robot}: goal node {self.nid(g)} is not a neighbour of node {self.nid(r.node)}: refused'
        r.goal = g
        r.blocked = k is not None and not self.physical[k]
        return None

    def advance(self, dt: float) -> List[str]:
        """Move every robot ``dt`` simulated seconds. Returns names that reached a node this call."""
        arrived = []
        self.ticks += 1
        if self.state != 'running':
            return arrived
        self.sim_time += dt
        for r in self.robots.values():
            if r.blocked:
                continue      # stays at the start of the blocked edge
            gx, gy = self.pos[r.goal]
            dx, dy = gx - r.x, gy - r.y
            dist = math.hypot(dx, dy)
            if dist < 1e-9:
                if not r.at_node or r.node != r.goal:
                    r.node, r.at_node = r.goal, True
                    arrived.append(r.name)
                continue
            r.yaw = math.atan2(dy, dx)
            step = self.cfg.speed * dt
            r.at_node = False
            if step >= dist:
                r.x, r.y = float(gx), float(gy)
                r.node, r.at_node = r.goal, True
                arrived.append(r.name)
            else:
                r.x += dx / dist * step
                r.y += dy / dist * step
        return arrived

    def odom(self, robot: str) -> Tuple[float, float, float]:
        r = self.robots[robot]
        if self.cfg.odom_noise_std > 0:
            nx, ny = self.rng.normal(0.0, self.cfg.odom_noise_std, 2)
            return r.x + float(nx), r.y + float(ny), r.yaw
        return r.x, r.y, r.yaw

    def probe_node(self, robot: str) -> Optional[int]:
        """The dense node whose edges the robot senses now: its node while on it, else its goal once
        within the map's ``arrival_radius`` of it (the rule the planners use to declare arrival: a
        probe that only came once the robot is exactly on the node would reach the planner after
        its arrival -- 0.3 s later at 1 m/s -- so its arrival could be announced without the reveal),
        else None (between nodes)."""
        r = self.robots[robot]
        if r.at_node:
            return r.node
        gx, gy = self.pos[r.goal]
        if not r.blocked and math.hypot(gx - r.x, gy - r.y) <= self.topo.arrival_radius:
            return r.goal
        return None

    def probes(self, robot: str, now: float) -> List[EdgeMsg]:
        """True status of the vulnerable edges at :meth:`probe_node` (empty while between nodes)."""
        v = self.probe_node(robot)
        if v is None:
            return []
        out = []
        for k in self.static.edges_at(v):
            if self.static.vulnerable[k]:
                a, b = self.static.pairs[k]
                out.append(EdgeMsg(edge=(self.nid(int(a)), self.nid(int(b))),
                                   status=EdgeStatus.known(bool(self.physical[k])).wire,
                                   reporter=robot, stamp=max(now, 0.0), source='sim',
                                   mission=self.cfg.mission_id, map_hash=self.topo.graph_tag()))
        return out

    # ---------------------------------------------------------------- team steps
    def on_robot_state(self, msg: RobotState, now: float) -> List[object]:
        """Record a planner's progress; step the env when the team step is complete.

        Returns messages to publish (TargetFound, MissionStatus)."""
        r = self.robots.get(msg.robot)
        if r is None:
            return []
        r.heard, r.alive = now, msg.alive
        r.stamp, r.heard_tick = max(r.stamp, float(msg.stamp)), self.ticks
        if self.topo.has_node(msg.node):
            r.reported.setdefault(msg.step, self.topo.index(msg.node))
        return self.try_team_step(now)

    def lag_bound(self) -> float:
        """Sim seconds a planner's clock may be behind the sim's before :meth:`hold_for` holds it."""
        return max(self.cfg.max_planner_lag_s, PLANNER_LAG_TICKS * self.cfg.time_scale / self.cfg.odom_rate_hz)

    def hold_for(self, now: float) -> List[str]:
        """Live robots whose planner is behind the sim clock ``now`` (see the module docstring): its
        newest RobotState stamped more than :meth:`lag_bound` before ``now``, and heard within the
        last HOLD_LIMIT_WALL_S x ``odom_rate_hz`` ticks. The node does not advance the clock at a tick
        where this is not empty (counted in ``held_ticks``). Empty with ``max_planner_lag_s`` 0, before
        a robot's first RobotState and once the mission ended."""
        if self.cfg.max_planner_lag_s <= 0 or self.state != 'running':
            return []
        bound, patience = self.lag_bound(), math.ceil(HOLD_LIMIT_WALL_S * self.cfg.odom_rate_hz)
        late = [r.name for r in self.robots.values()
                if r.alive and r.heard_tick >= 0 and now - r.stamp > bound and self.ticks - r.heard_tick <= patience]
        self.held_ticks += bool(late)
        return late

    def check_liveness(self, now: float) -> List[object]:
        for r in self.robots.values():
            if r.alive and now - r.heard > self.cfg.robot_timeout_s:
                r.alive = False
        return self.try_team_step(now)

    def try_team_step(self, now: float) -> List[object]:
        out: List[object] = []
        while self.state == 'running':
            t = int(self.env.knowledge.t[0])
            live = [r for r in self.robots.values() if r.alive]
            if not live or any(t + 1 not in r.reported for r in live):
                break
            old = self.env.knowledge.positions[0].copy()
            actions = np.zeros((1, len(self.names)), np.int64)
            for i, name in enumerate(self.names):
                r = self.robots[name]
                new = r.reported.get(t + 1, int(old[i])) if r.alive else int(old[i])
                slots = self.static.action_nodes(np.asarray([old[i]]))[0]
                hit = np.flatnonzero(slots == new)
                actions[0, i] = int(hit[0]) if len(hit) else 0
            try:
                _, _, done, info = self.env.step(actions)
            except ValueError:
                # a move the env's knowledge does not allow (should not happen): keep the team still
                _, _, done, info = self.env.step(np.zeros_like(actions))
            if info['captured'][0]:
                self.state, self.capture_time = 'captured', int(self.env.knowledge.t[0])
                self.captor = self._captor()
            elif done[0]:
                self.state = 'timeout'
            self.log.append(self._log_record(info['reveals'], now))
            self.t = int(self.env.knowledge.t[0])
            if self.state == 'captured':
                out.append(TargetFound(robot=self.captor, node=self.nid(self.target), stamp=max(now, 0.0),
                                       mission=self.cfg.mission_id, map_hash=self.topo.graph_tag()))
            out.append(self.mission_status(now))
        return out

    def health(self, wall_now: float) -> List[Health]:
        """``real-time factor`` (simulated / wall seconds and ticks per wall second since the previous
        call, or since start; ``wall_now`` in the seconds of ``wall_clock``) and ``mission`` (state,
        robots counted gone)."""
        t0, sim0, ticks0, held0 = self._health_mark
        self._health_mark = (wall_now, self.sim_time, self.ticks, self.held_ticks)
        wall = wall_now - t0
        rtf = (self.sim_time - sim0) / wall if wall > 0 else 0.0
        rate = (self.ticks - ticks0) / wall if wall > 0 else 0.0
        held = (self.held_ticks - held0) / max(self.ticks - ticks0, 1)
        cfg = self.cfg
        values = [('real_time_factor', f'{rtf:.3f}'), ('time_scale', f'{cfg.time_scale:g}'),
                  ('sim_time_s', f'{self.sim_time:.3f}'), ('tick_rate_hz', f'{rate:.1f}'),
                  ('odom_rate_hz', f'{cfg.odom_rate_hz:g}'), ('held_for_planners', f'{held:.3f}')]
        problems = []
        if self.state == 'running' and wall > 0 and rate < SLOW_TICK_FRACTION * cfg.odom_rate_hz:
            problems.append((WARN, f'the sim ticks at {rate:.1f} Hz, not {cfg.odom_rate_hz:g} Hz: it is short of CPU, so '
                                   f'odometry comes late and robots jump {cfg.speed * cfg.time_scale / max(rate, 1e-9):.2f} m '
                                   f'per tick; lower time_scale or the machine\'s load'))
        ok = (f'real-time factor {rtf:.2f} (time_scale {cfg.time_scale:g}), {rate:.1f} ticks/s'
              + (f', the clock waited for the planners at {held:.0%} of the ticks' if held > 0 else '')
              if self.state == 'running' else f'mission {self.state}: the sim clock stopped at {self.sim_time:.1f} s')
        report = [summarize('real-time factor', problems, ok, values)]
        gone = [r.name for r in self.robots.values() if not r.alive]
        step = int(self.env.knowledge.t[0])
        problems = [(WARN, f'robot{"s" if len(gone) > 1 else ""} {", ".join(gone)} silent for more than '
                           f'robot_timeout_s {cfg.robot_timeout_s:g} s (or reported alive=false): counted as gone, '
                           f'standing at its node in the episode')] if gone else []
        report.append(summarize('mission', problems, f'{self.state} at step {step} of {self.static.T}; robots '
                                                     f'{", ".join(self.names)}',
                                [('state', self.state), ('step', step), ('robots_gone', ', '.join(gone) or 'none')]))
        return report

    def mission_status(self, now: float) -> MissionStatus:
        return MissionStatus(state=self.state, step=int(self.env.knowledge.t[0]), capture_time=self.capture_time,
                             robots=tuple(self.names), stamp=max(now, 0.0),
                             mission=self.cfg.mission_id, map_hash=self.topo.graph_tag())

    def initial_messages(self, now: float) -> List[object]:
        out: List[object] = []
        if self.state == 'captured':
            out.append(TargetFound(robot=self.captor, node=self.nid(self.target), stamp=max(now, 0.0),
                                       mission=self.cfg.mission_id, map_hash=self.topo.graph_tag()))
        out.append(self.mission_status(now))
        return out

    def node_sequence(self) -> List[List[int]]:
        """``[T+1][N]`` node ids per step from the episode log."""
        return [[rec['robots'][n] for n in self.names] for rec in self.log]
