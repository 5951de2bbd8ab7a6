"""Pure step machine of one robot's STAGE planner (no rclpy; the node is a thin adapter).

Every input is a method taking the time ``now`` (seconds of the node clock) and returning a list of
:class:`Command` (goals to send, messages to publish, log lines). The adapter executes them.

Phases::

    INIT --(startup_wait_s: resume from own last state or start at the map's start node)--> PROBING
    PROBING --(every unknown vulnerable edge at the node reported, or probe_timeout_s)--> WAITING
    WAITING --(lockstep: every live teammate reached this step; both timings: + the reveals at the nodes
            teammates just announced, each wait bounded by probe_timeout_s from that announcement)
            --> decide --> NAVIGATING (a 'stay': lockstep goes straight to the next step's PROBING,
            async holds for async_stay_s)
    NAVIGATING --(odometry within arrival_radius of the goal)--> step += 1, PROBING
    NAVIGATING --(watchdog: no progress, goal resent once, still none, while odometry keeps coming)
            --> edge reported BLOCKED (source 'watchdog'), WAITING at the same step (decide again)
    NAVIGATING --(the navigation stack aborts / cancels / twice rejects the goal, or ends it with a
            failure code: on_nav_result) --> edge reported BLOCKED at once (source 'nav'), WAITING
            at the same step (decide again), as for the watchdog's verdict
    NAVIGATING --(no valid odometry for nav_timeout_s)--> odometry lost: held (no watchdog verdict,
            no report) until odometry returns; then the goal is re-sent and the watchdog restarts
    any --(TargetFound / MissionStatus not running)--> HOLDING;   step == horizon --> DONE

Paused (:meth:`PlannerCore.set_paused`, the node's lifecycle state ``inactive``): no decision is
made, so no new goal goes out; everything else goes on (the goal being driven to is reached and
probed, heartbeats, reveals and relays keep flowing), so a lockstep team waits for this robot at
its node instead of counting it gone. Unpausing decides at once if the step is ready.

Step semantics equal :mod:`stage_planner.core.env`: step t = number of moves made; at each step the
team's knowledge (edge statuses, belief) is updated exactly as the pure environment does, so in
lockstep every planner computes the same joint action (B = 1, greedy) as the pure rollout.

Reveal ordering (the episode contract: a step's reveals are known to the whole team before the
next decision). (1) A planner announces reaching step t+1 (RobotState) only when PROBING is over,
i.e. after its probe result for the node is applied and published on /stage/edge_status; while
PROBING, its heartbeat repeats its last announced state (the step it is leaving), never the new
step. (2) RobotState and EdgeStatus are separate topics with no ordering between them, so a
teammate's announcement can arrive before its reveal: a planner does not decide while a live
teammate's announced node still has unknown vulnerable edges, for at most probe_timeout_s counted
from when that announcement was HEARD (not from when this planner began waiting: in real time a
fast robot may wait much longer than probe_timeout_s for the slowest one). On timeout (the
teammate's own probe timed out -- a real robot with no perception / operator report there -- or a
message was lost) the edges stay unknown, a throttled warning is logged, and the team decides with
them prior-weighted; a late report is applied (and relayed) when it arrives and counts from the
next decision on. The sim bridge reports a robot's probe as soon as it is within the arrival radius
of its goal (sim_core.SimCore.probe_node), so in simulation the probe is never what waits.

Team knowledge comes only from shared topics (RELIABLE + TRANSIENT_LOCAL). Every edge status this
planner learns from a teammate is re-broadcast once (relay), so a planner that restarts receives
every reveal as long as one planner that knew it is alive. Own progress (step, node, belief) is
persisted by the adapter (``resume_record`` / ``resume=``) because a killed planner's own DDS
writer, and with it its transient-local history, is gone.

Gone teammates (silent > teammate_timeout_s or alive=false): no longer waited for; they stay in
the team observation at their last node (the policy was trained on a fixed team size, so they
cannot be removed from the tensors; their last node keeps being observed as empty of the target,
which is true for a stopped robot).

Untrusted input (any node on the domain can publish): every payload is validated (codec + map,
including who may report an edge); a rejected one changes nothing and gives one warning,
throttled by the kind of problem (never by the payload). Odometry must be on the map and
physically reachable from the last accepted pose (``max_speed``). A teammate's RobotState that
skips steps ahead of what we know of it is rejected; when the teammate's own states keep
contradicting our record of it for DISPUTE_HEARTBEATS heartbeats, its latest state replaces the
record, so one forged state cannot make us ignore the real robot for longer than that. A
'blocked' report beats a 'passable' one whoever sent it (the knowledge model: BLOCKED is final),
and the robot's own probe at its node also decides edges a teammate already reported passable.
"""
from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from stage_msgs_py.codec import (OPERATOR, EdgeStatus as EdgeMsg, MessageError, MissionStatus, RobotState,
                                 TargetFound, check_against_map, from_json, same_mission)
from topo_map.edge_status import EdgeStatus
from topo_map.map_model import TopoMap

from stage_planner.core.env import TeamKnowledge, status_may_change
from stage_planner.core.observation import MapStatic
from stage_planner.runtime.arrival import OdomFilter, edge_yaw, max_edge_length
from stage_planner.runtime.edge_probe import EdgeProbe, TopicEdgeProbe
from stage_planner.runtime.goal_backend import NavOutcome, PoseGoal
from stage_planner.runtime.health import Incidents, planner_health
from stage_planner.runtime.parameters import PlannerConfig, arrival_radius_for
from stage_planner.runtime.watchdog import NavWatchdog, WatchdogVerdict


INIT_SETTLE_S = 0.5   # after the last teammate's first message, before leaving INIT early
DISPUTE_HEARTBEATS = 2   # a teammate contradicting our record of it this many heartbeats long is believed


class Phase(enum.Enum):
    INIT = 'init'
    PROBING = 'probing'
    WAITING = 'waiting'
    NAVIGATING = 'navigating'
    HOLDING = 'holding'
    DONE = 'done'


# --------------------------------------------------------------------------- commands
@dataclass(frozen=True)
class SendGoal:
    goal: PoseGoal


@dataclass(frozen=True)
class Publish:
    """Publish ``msg`` on its shared topic (EdgeStatus / RobotState)."""
    msg: object


@dataclass(frozen=True)
class Log:
    level: str      # 'info' | 'warn' | 'error'
    text: str


@dataclass(frozen=True)
class Fatal:
    """The planner must not go on (another mission is live on its ROS domain): one line for the operator."""
    text: str


Command = object   # SendGoal | Publish | Log | Fatal


# --------------------------------------------------------------------------- teammates
@dataclass
class Teammate:
    name: str
    step: int = -1                 # latest step reported
    node: int = -1                 # dense node at that step
    mode: str = 'idle'
    goal: int = -1                 # dense goal of the latest report
    alive: bool = True
    heard: float = -math.inf       # wall time of the last valid message
    history: Dict[int, int] = field(default_factory=dict)   # step -> dense node
    reached: Dict[int, float] = field(default_factory=dict)  # step -> wall time its report was first heard
    disputed: float = math.inf     # since when its states contradict our record (inf: they do not)


class PlannerCore:
    """One robot's planner.

    Args:
        topo: the map (overrides applied). cfg: validated :class:`PlannerConfig`.
        knowledge: a :class:`RuntimeKnowledge` (team knowledge + policy).
        probe: where reveals at this robot's node come from (default :class:`TopicEdgeProbe`).
        resume: a previous :meth:`resume_record` (restart), or None.
    """

    def __init__(self, topo: TopoMap, cfg: PlannerConfig, knowledge, now: float,
                 probe: Optional[EdgeProbe] = None, resume: Optional[dict] = None):
        self.topo, self.cfg, self.kn = topo, cfg, knowledge
        self.probe = probe if probe is not None else TopicEdgeProbe()
        self.names = list(topo.robot_names)
        self.me = cfg.robot
        self.me_idx = self.names.index(self.me)
        self.N = len(self.names)
        self.pos_xy = topo.positions()                                   # [n, 2]
        self.pairs = topo.edge_index_pairs()                             # [E, 2]
        self.vulnerable = topo.vulnerable_mask()                         # [E]
        self.radius = arrival_radius_for(cfg, topo)
        self.horizon = int(topo.scenario.horizon)
        self.odom_filter = OdomFilter(self.pos_xy, max_edge_length(self.pos_xy, self.pairs), cfg.odom_max_factor,
                                      cfg.max_speed, self.radius)
        self.watchdog = NavWatchdog(cfg.nav_timeout_s, cfg.progress_epsilon)
        self.team: Dict[str, Teammate] = {r: Teammate(r) for r in self.names if r != self.me}

        self.phase = Phase.INIT
        self.mission_running = False      # our own mission's status said 'running': it is live, even in INIT
        self.init_deadline = now + cfg.startup_wait_s
        self.resume = resume
        self.step = 0
        self.node = self.topo.robot_start_indices()[self.me_idx]
        self.goal = self.node
        self.phase_since = now           # when the current phase began
        self.started_at = now            # when INIT ended (a never-heard teammate times out from here)
        self.map_hash = topo.content_hash()
        self.pose: Optional[tuple] = None  # last valid (x, y, yaw)
        self.odom_at = -math.inf           # when the last valid pose came
        self.odom_lost = False             # navigating with no valid odometry for nav_timeout_s
        self.stop_reason = ''
        self.last_state_pub = -math.inf
        self.announced: Optional[RobotState] = None   # the last RobotState published (PROBING heartbeat)
        self.decisions = 0
        self._warned: Dict[str, float] = {}
        self._suppressed: Dict[str, int] = {}
        self.rejected = 0                # messages rejected with a warning (all topics)
        self.history: Dict[int, int] = {}   # own step -> dense node
        self.wire_reveals: Dict[tuple, str] = {}   # edge ids -> status, every valid EdgeStatus received
        self._init_reveals: List[tuple] = []       # (edge row, status, source, reporter) applied during INIT
        self.incidents = Incidents()                # faults handled, for the health report (health())
        self.paused = False                         # no new decisions (lifecycle inactive): set_paused

    # ================================================================ helpers
    def _warn(self, key: str, text: str, now: float) -> List[Command]:
        """A throttled warning: at most one per ``key`` every warn_throttle_s."""
        last = self._warned.get(key, -math.inf)
        if now - last < self.cfg.warn_throttle_s:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return []
        self._warned[key] = now
        n = self._suppressed.pop(key, 0)
        return [Log('warn', text + (f' ({n} similar suppressed)' if n else ''))]

    def _reject(self, key: str, text: str, now: float) -> List[Command]:
        self.rejected += 1
        return self._warn(key, text, now)

    def nid(self, v: int) -> int:
        return int(self.topo.node_ids[v])

    def _state_msg(self, now: float, mode: str, alive: bool = True) -> RobotState:
        return RobotState(robot=self.me, node=self.nid(self.node), goal=self.nid(self.goal), step=self.step,
                          mode=mode, alive=alive, stamp=max(now, 0.0), mission=self.cfg.mission_id,
                          map_hash=self.topo.graph_tag())

    def _mode(self) -> str:
        return {Phase.NAVIGATING: 'moving', Phase.HOLDING: 'holding', Phase.DONE: 'done',
                Phase.INIT: 'idle'}.get(self.phase, 'arrived')

    def _publish_state(self, now: float) -> List[Command]:
        self.last_state_pub = now
        self.announced = self._state_msg(now, self._mode())
        return [Publish(self.announced)]

    def _heartbeat(self, now: float) -> List[Command]:
        """Liveness. While PROBING, ``self.step`` already counts the node just reached, but the team
        must not hear of that arrival before its probe result (a lockstep teammate would decide the
        next step at once, without the reveal): repeat the last announced state instead."""
        if self.phase != Phase.PROBING:
            return self._publish_state(now)
        self.last_state_pub = now
        if self.announced is None:     # nothing announced yet (start-up / resume): stay silent
            return []
        return [Publish(dataclasses.replace(self.announced, stamp=max(now, 0.0)))]

    def snapshot(self) -> tuple:
        """Everything a message could change (tests compare it before/after a rejected message)."""
        team = tuple((t.name, t.step, t.node, t.alive, tuple(sorted(t.history.items()))) for t in self.team.values())
        return (self.phase, self.step, self.node, self.goal, self.kn.status.tobytes(),
                np.round(self.kn.belief, 12).tobytes(), team, self.stop_reason)

    def reconfigure(self, cfg: PlannerConfig) -> None:
        """Take the live parameters (timeouts, throttle) of a validated ``cfg`` from now on."""
        self.cfg = cfg
        self.watchdog.timeout_s, self.watchdog.epsilon = cfg.nav_timeout_s, cfg.progress_epsilon

    def set_paused(self, paused: bool, now: float) -> List[Command]:
        """Stop (``True``) or resume (``False``) deciding; resuming decides now if the step is ready."""
        self.paused = paused
        return [] if paused else self._try_decide(now)

    def health(self, now: float, last_decision_ms: Optional[float] = None, policy_label: str = '') -> list:
        """The planner's health for ``/diagnostics`` (:func:`stage_planner.runtime.health.planner_health`)."""
        return planner_health(self, now, last_decision_ms, policy_label)

    def resume_record(self) -> dict:
        """What the adapter persists after each step (restart support)."""
        return {'robot': self.me, 'map_hash': self.map_hash, 'step': self.step,
                'node': self.nid(self.node), 'knowledge': self.kn.record(),
                'phase': self.phase.value, 'stop_reason': self.stop_reason}

    # ================================================================ start-up
    def tick(self, now: float) -> List[Command]:
        """Timers: start-up, probe timeout, teammate timeouts, watchdog, heartbeat."""
        out: List[Command] = []
        if self.phase == Phase.INIT:
            # start at the deadline, or once every teammate was heard (+ a settle time for the
            # transient-local history on the other topics): a restarted planner resumes quickly
            heard = [t.heard for t in self.team.values()]
            if now >= self.init_deadline or (heard and min(heard) > -math.inf
                                             and now - max(heard) >= min(INIT_SETTLE_S, self.cfg.startup_wait_s)):
                out += self._start(now)
            return out
        out += self._check_teammates(now)
        if self.phase == Phase.PROBING:
            out += self._try_finish_probe(now)
        elif self.phase == Phase.WAITING:
            out += self._try_decide(now)
        elif self.phase == Phase.NAVIGATING and self.goal == self.node:
            if now - self.phase_since >= self.cfg.async_stay_s:
                out += self._arrive(now)
        elif self.phase == Phase.NAVIGATING:
            out += self._check_watchdog(now)
        if now - self.last_state_pub >= self.cfg.state_period_s:
            out += self._heartbeat(now)
        return out

    def _start(self, now: float) -> List[Command]:
        out: List[Command] = []
        self.started_at = now
        r = self.resume
        if r and r.get('robot') == self.me and r.get('map_hash') == self.map_hash \
                and self.topo.has_node(r.get('node', -1)):
            self.step = int(r['step'])
            self.node = self.goal = self.topo.index(int(r['node']))
            if r.get('knowledge'):
                self.kn.restore(r['knowledge'])
                for k, s, src, who in self._init_reveals:   # learnt over DDS while we were down
                    out += self._apply_edge(k, s, src, now, who)[1]
            out.append(Log('info', f'resuming at step {self.step}, node {r["node"]} (from own last state)'))
            if r.get('phase') in (Phase.HOLDING.value, Phase.DONE.value):
                self.phase, self.stop_reason = Phase(r['phase']), r.get('stop_reason', '')
                return out + self._publish_state(now)
        else:
            if r:
                out.append(Log('warn', 'ignoring resume record: it belongs to another robot or map'))
            out.append(Log('info', f'starting fresh at step 0, node {self.nid(self.node)}'))
        self.history[self.step] = self.node
        self.phase, self.phase_since = Phase.PROBING, now
        heard = ', '.join(f'{t.name} step {t.step}' for t in self.team.values() if t.step >= 0) or 'none'
        wire = ', '.join(f'[{a}, {b}] {s}' for (a, b), s in sorted(self.wire_reveals.items())) or 'none'
        out.append(Log('info', f'at start-up received reveals: {wire}; teammates: {heard}'))
        return out + self._try_finish_probe(now)

    # ================================================================ teammates
    def _check_teammates(self, now: float) -> List[Command]:
        out: List[Command] = []
        for t in self.team.values():
            if t.alive and now - t.heard > self.cfg.teammate_timeout_s and self.phase != Phase.INIT:
                if t.heard == -math.inf and now - self.started_at < self.cfg.teammate_timeout_s:
                    continue   # never heard: give it teammate_timeout_s from our start
                t.alive = False
                out.append(Log('warn', f'teammate {t.name} silent for more than {self.cfg.teammate_timeout_s:g} s:'
                                       f' counted as gone (last node {self.nid(t.node) if t.node >= 0 else "?"})'))
        if out and self.phase == Phase.WAITING:
            out += self._try_decide(now)
        return out

    def _live_teammates(self) -> List[Teammate]:
        return [t for t in self.team.values() if t.alive]

    def team_nodes(self, step: int) -> np.ndarray:
        """``[N]`` dense node of every robot at ``step`` (teammates: that step's report, else latest)."""
        out = np.zeros(self.N, dtype=np.int64)
        for i, name in enumerate(self.names):
            if name == self.me:
                out[i] = self.history.get(step, self.node)
            else:
                t = self.team[name]
                # lockstep: where it was at this step; async: where it is now
                v = t.history.get(step, t.node) if self.cfg.timing == 'lockstep' else t.node
                out[i] = v if v >= 0 else self.topo.robot_start_indices()[i]
        return out

    # ================================================================ edge knowledge
    def unknown_at(self, v: int) -> List[int]:
        """Edge rows at dense node ``v`` whose status is still unknown (what a probe there reveals)."""
        return [int(k) for k in self.kn.static.edges_at(v) if self.kn.status[k] == EdgeStatus.UNKNOWN]

    def _apply_edge(self, k: int, status: EdgeStatus, source: str, now: float,
                    reporter: str) -> tuple:
        """Apply one edge report by the knowledge model's status-change rule (a known status is
        final, except that BLOCKED beats PASSABLE, whoever reports it). Returns (changed, commands)."""
        old = EdgeStatus(int(self.kn.status[k]))
        if old == status:
            return False, []
        a, b = self.pairs[k]
        if not status_may_change(old, status):
            return False, self._reject(f'edge_conflict:{k}:{status}', f'rejected edge_status for edge [{self.nid(a)}, {self.nid(b)}] '
                                       f'from {reporter} (source {source}): says {status.name.lower()} but it is known '
                                       f'{old.name.lower()}', now)
        out: List[Command] = []
        if old == EdgeStatus.PASSABLE and source not in ('watchdog', 'nav', 'operator'):
            # an observation contradicts an earlier 'passable' (a forged or wrong report): blocked wins
            out = self._warn(f'edge_conflict:{k}:{status}', f'edge [{self.nid(a)}, {self.nid(b)}]: {reporter} (source '
                             f'{source}) observes it blocked, it was reported passable: taking blocked', now)
        self.kn.apply(k, status)
        return True, out

    def _edge_msg(self, k: int, status: EdgeStatus, now: float, source: str, reporter: Optional[str] = None) -> EdgeMsg:
        a, b = self.pairs[k]
        return EdgeMsg(edge=(self.nid(a), self.nid(b)), status=status.wire,
                       reporter=reporter or self.me, stamp=max(now, 0.0), source=source,
                       mission=self.cfg.mission_id, map_hash=self.topo.graph_tag())

    def _other_mission(self, msg, now: float) -> Optional[List[Command]]:
        """None for a message of this mission; else the answer to one of another mission on our domain:
        before the start (INIT, our own mission not yet heard running) the planner refuses to run beside
        it; once its own mission is live it ignores the other one (warning), which must refuse instead."""
        if same_mission(msg, self.cfg.mission_id):
            return None
        if self.phase == Phase.INIT and not self.mission_running:
            return [Fatal(f'another mission ({msg.mission!r}, heard on its {msg.KIND}) is live on this ROS domain; '
                          f'this is mission {self.cfg.mission_id!r}: give each mission its own ROS_DOMAIN_ID')]
        return self._reject('other_mission', f'ignored a {msg.KIND} of mission {msg.mission!r} (this is mission '
                            f'{self.cfg.mission_id!r}): another mission shares this ROS domain', now)

    # ================================================================ shared-topic inputs
    def on_text(self, kind: str, text, now: float) -> List[Command]:
        """A raw JSON payload from a shared topic (``kind`` = message kind of that topic)."""
        try:
            msg = from_json(text, kind)
            other = self._other_mission(msg, now)   # before the map checks: another mission may run another map
            if other is not None:
                return other
            check_against_map(msg, self.topo)
        except MessageError as e:   # throttled by the kind of problem: a flood of payloads stays quiet
            return self._reject(f'bad_{kind}:{e.code}', f'rejected message: {e}', now)
        if kind == 'edge_status':
            return self.on_edge_status(msg, now)
        if kind == 'robot_state':
            return self.on_robot_state(msg, now)
        if kind == 'target_found':
            return self.on_target_found(msg, now)
        if kind == 'mission_status':
            return self.on_mission_status(msg, now)
        return []

    def on_probe_text(self, text, now: float) -> List[Command]:
        """A raw JSON EdgeStatus from ``/<robot>/edge_probe``."""
        try:
            msg = from_json(text, 'edge_status')
            other = self._other_mission(msg, now)
            if other is not None:
                return other
            check_against_map(msg, self.topo)
        except MessageError as e:
            return self._reject(f'bad_probe:{e.code}', f'rejected edge_probe message: {e}', now)
        if msg.reporter not in (self.me, OPERATOR):
            return self._reject('probe_reporter', f'rejected edge_probe message: reporter {msg.reporter!r} is neither '
                                f'{self.me} nor {OPERATOR!r}', now)
        k = self.topo.edge_row(*msg.edge)
        status = EdgeStatus.known(msg.passable)
        if isinstance(self.probe, TopicEdgeProbe):
            self.probe.feed(k, status)
        if self.phase == Phase.PROBING:
            return self._try_finish_probe(now)
        if self.phase in (Phase.WAITING, Phase.NAVIGATING) and status == EdgeStatus.BLOCKED \
                and k in self._probe_edges(self.node) and self.kn.status[k] == EdgeStatus.PASSABLE:
            # our own sensors at our node contradict a teammate's 'passable': ours count, now (and
            # if we are setting off along that very edge, we decide again)
            out = self._apply_probe(k, status, now)
            if self.phase == Phase.WAITING or self.kn.edge_id(self.node, self.goal) == k:
                out += self._decide_again(now)
            return out
        return []

    def on_edge_status(self, msg: EdgeMsg, now: float) -> List[Command]:
        k = self.topo.edge_row(*msg.edge)
        self.wire_reveals.setdefault(msg.edge, msg.status)
        status = EdgeStatus.known(msg.passable)
        if status == EdgeStatus.PASSABLE and not self.vulnerable[k]:
            return []   # a non-vulnerable edge is passable unless a watchdog said otherwise
        changed, out = self._apply_edge(k, status, msg.source, now, msg.reporter)
        if changed and self.phase == Phase.INIT:
            self._init_reveals.append((k, status, msg.source, msg.reporter))
        if changed:
            # relay once so the reveal outlives its original publisher (restart recovery)
            out.append(Publish(msg))
            if self.phase == Phase.WAITING:
                out += self._try_decide(now)
        return out

    def on_robot_state(self, msg: RobotState, now: float) -> List[Command]:
        if msg.robot == self.me:
            if self.phase == Phase.INIT and (self.resume is None or msg.step > int(self.resume.get('step', -1))) \
                    and msg.alive:
                self.resume = {'robot': self.me, 'map_hash': self.map_hash, 'step': msg.step,
                               'node': msg.node}
            return []     # our own echo
        t = self.team[msg.robot]
        v = self.topo.index(msg.node)
        out: List[Command] = []
        why = self._state_conflict(t, msg, v)
        if why is not None:
            t.disputed = min(t.disputed, now)
            hold_s = DISPUTE_HEARTBEATS * self.cfg.state_period_s
            if now - t.disputed < hold_s:
                return self._reject(f'{why[0]}:{msg.robot}', f'rejected robot_state from {msg.robot}: {why[1]}', now)
            # the teammate itself keeps saying so: what we knew of it was forged (or it resumed from
            # an older record); its own latest state replaces our record from that step on
            out += self._warn(f'adopt_state:{msg.robot}', f'{msg.robot} has contradicted our record of it for {hold_s:g} s '
                              f'({why[1]}): taking its step {msg.step} at node {msg.node}', now)
            t.history = {s_: n for s_, n in t.history.items() if s_ < msg.step}
            t.reached = {s_: w for s_, w in t.reached.items() if s_ < msg.step}
        t.disputed = math.inf
        if not t.alive and msg.alive:
            out.append(Log('info', f'teammate {msg.robot} is back'))
        t.step, t.node, t.mode, t.alive, t.heard = msg.step, v, msg.mode, msg.alive, now
        t.goal = self.topo.index(msg.goal)
        if msg.step not in t.history:
            t.reached[msg.step] = now      # dates the bounded wait for its reveals (_team_ready)
        t.history[msg.step] = v
        if not msg.alive:
            out.append(Log('warn', f'teammate {msg.robot} reports alive=false: counted as gone'))
        if self.phase == Phase.WAITING:
            out += self._try_decide(now)
        return out

    def _state_conflict(self, t: Teammate, msg: RobotState, v: int) -> Optional[tuple]:
        """``(kind, reason)`` if ``msg`` does not follow what we know of teammate ``t``, else None."""
        if msg.step < t.step:
            return 'stale_state', f'step {msg.step} is older than its known step {t.step}'
        if t.step >= 0 and msg.step > t.step + 1:
            return 'skip_state', f'step {msg.step} skips ahead of its known step {t.step}'
        known = t.history.get(msg.step)
        if known is not None and known != v:
            return 'conflict_state', f'node {msg.node} at step {msg.step} contradicts node {self.nid(known)} already reported'
        return None

    def on_target_found(self, msg: TargetFound, now: float) -> List[Command]:
        if self.phase in (Phase.HOLDING, Phase.DONE):
            return []
        # the finder must be at (or heading for) the node it names, as far as we know
        v = self.topo.index(msg.node)
        if msg.robot == self.me:
            where = {self.node, self.goal} if self.phase != Phase.INIT else {v}
        else:
            t = self.team[msg.robot]
            where = {t.node, t.goal} if t.node >= 0 else {v}
        if v not in where:
            return self._reject(f'conflict_found:{msg.robot}', f'rejected target_found: {msg.robot} is not at or '
                                f'heading for node {msg.node} (known: {sorted(self.nid(w) for w in where if w >= 0)})', now)
        return self._hold(now, f'target found by {msg.robot} at node {msg.node}')

    def on_mission_status(self, msg: MissionStatus, now: float) -> List[Command]:
        self.mission_running = self.mission_running or msg.state == 'running'
        if msg.state == 'running' or self.phase in (Phase.HOLDING, Phase.DONE):
            return []
        return self._hold(now, f'mission {msg.state} at step {msg.step}')

    def _hold(self, now: float, why: str) -> List[Command]:
        self.watchdog.stop()
        self.phase, self.stop_reason = Phase.HOLDING, why
        return [Log('info', f'holding: {why}')] + self._publish_state(now)

    # ================================================================ odometry
    def on_odom(self, x: float, y: float, yaw: float, now: float, stamp: Optional[float] = None) -> List[Command]:
        """A pose in the map frame; ``stamp`` is when it was measured (its header stamp, the clock of
        ``now``; None or 0: unknown, taken as ``now``; a stamp after ``now`` counts as ``now``)."""
        t = now if not stamp or not math.isfinite(stamp) else min(stamp, now)
        why = ('odom_heading', 'heading is not finite') if not math.isfinite(yaw) else self.odom_filter.check(x, y, t)
        if why is not None:
            self.rejected += 1
            return self._warn(why[0], f'ignored odometry: {why[1]}', now)
        self.pose, self.odom_at = (x, y, yaw), now
        if self.phase != Phase.NAVIGATING or self.goal == self.node:   # (an async stay ends in tick)
            self.odom_lost = False
            return []
        gx, gy = self.pos_xy[self.goal]
        d = math.hypot(gx - x, gy - y)
        out: List[Command] = []
        if self.odom_lost:
            self.odom_lost = False
            self.watchdog.start(now, d)
            out += [Log('info', f'odometry is back: re-sending the goal node {self.nid(self.goal)}'),
                    SendGoal(self.goal_pose())]
        self.watchdog.progress(now, d)
        if d <= self.radius:
            return out + self._arrive(now)
        return out

    def _arrive(self, now: float) -> List[Command]:
        self.watchdog.stop()
        self.step += 1
        self.node = self.goal
        self.history[self.step] = self.node
        self.phase, self.phase_since = Phase.PROBING, now
        return self._try_finish_probe(now)

    # ================================================================ probing
    def _probe_edges(self, v: int) -> List[int]:
        """Vulnerable edge rows at ``v`` that our probe there decides: the unknown ones, and those a
        teammate reported passable (our own observation overrides it; BLOCKED is final)."""
        return [int(k) for k in self.kn.static.edges_at(v)
                if self.vulnerable[k] and self.kn.status[k] != EdgeStatus.BLOCKED]

    def _apply_probe(self, k: int, status: EdgeStatus, now: float) -> List[Command]:
        changed, out = self._apply_edge(k, status, 'probe', now, self.me)
        return out + ([Publish(self._edge_msg(k, status, now, 'probe'))] if changed else [])

    def _try_finish_probe(self, now: float) -> List[Command]:
        out: List[Command] = []
        found = self.probe.lookup_all(self._probe_edges(self.node))
        for k, s in found.items():
            out += self._apply_probe(k, s, now)
        left = self.unknown_at(self.node)
        if left and now - self.phase_since < self.cfg.probe_timeout_s:
            return out
        self.incidents.probe_ended(self.step, self.nid(self.node), len(left), bool(found))
        if left:
            out += self._warn('probe_timeout', f'no probe result within {self.cfg.probe_timeout_s:g} s for '
                              f'{len(left)} edge(s) at node {self.nid(self.node)}: they stay unknown', now)
        self.phase, self.phase_since = Phase.WAITING, now
        out += self._publish_state(now)
        return out + self._try_decide(now)

    # ================================================================ deciding
    def _unrevealed(self) -> List[tuple]:
        """``(teammate, step, dense node)`` for every live teammate whose node at the step we decide
        on (lockstep: this step; async: its latest) still has unknown incident edges."""
        out = []
        for t in self._live_teammates():
            s = self.step if self.cfg.timing == 'lockstep' else t.step
            v = t.history.get(s, t.node)
            if v >= 0 and self.unknown_at(v):
                out.append((t, s, v))
        return out

    def _team_ready(self, now: float) -> bool:
        if self.cfg.timing == 'lockstep':
            for t in self._live_teammates():
                if t.step < self.step:
                    return False
        # a teammate publishes its reveals before announcing its arrival, but on another topic: wait
        # until they are in, at most probe_timeout_s from when we heard the announcement (see the
        # module docstring, "Reveal ordering")
        for t, s, _v in self._unrevealed():
            if now - t.reached.get(s, -math.inf) < self.cfg.probe_timeout_s:
                return False
        return True

    def _try_decide(self, now: float) -> List[Command]:
        if self.phase != Phase.WAITING or self.paused:
            return []
        if self.step >= self.horizon:
            self.phase, self.stop_reason = Phase.DONE, f'horizon {self.horizon} reached'
            return [Log('info', f'done: {self.stop_reason}')] + self._publish_state(now)
        if not self._team_ready(now):
            return []
        out: List[Command] = []
        for t, _s, v in self._unrevealed():
            self.incidents.reveal_misses += 1
            out += self._warn(f'reveal_timeout:{t.name}:{v}', f'no reveal for the unknown edge(s) at node {self.nid(v)} '
                              f'within {self.cfg.probe_timeout_s:g} s of {t.name} announcing it: deciding with them '
                              f'unknown', now)
        return out + self._decide(now)

    def _decide(self, now: float) -> List[Command]:
        nodes = self.team_nodes(self.step)
        slot = int(self.kn.decide(nodes, self.step, self.me_idx))
        self.decisions += 1
        nbrs = self.kn.action_nodes(self.node)                       # [A]
        target = int(nbrs[slot]) if 0 <= slot < len(nbrs) else self.node
        if target != self.node:
            k = self.kn.edge_id(self.node, target)
            if k is None or self.kn.status[k] != EdgeStatus.PASSABLE:
                target = self.node
        self.goal = target
        if target == self.node:     # stay: the goal is the current node (current heading)
            if self.cfg.timing == 'lockstep':   # the move is instantaneous; teammates pace the steps
                return [SendGoal(self.goal_pose())] + self._publish_state(now) + self._arrive(now)
            # async: a stay lasts async_stay_s (else a staying robot would run through its steps at once)
            self.phase, self.phase_since = Phase.NAVIGATING, now
            return [SendGoal(self.goal_pose())] + self._publish_state(now)
        self.phase, self.phase_since = Phase.NAVIGATING, now
        d = math.inf
        if self.pose is not None:
            gx, gy = self.pos_xy[target]
            d = math.hypot(gx - self.pose[0], gy - self.pose[1])
        self.watchdog.start(now, d)
        return [SendGoal(self.goal_pose())] + self._publish_state(now)

    def goal_pose(self) -> PoseGoal:
        """The current goal as a map-frame pose: heading along the edge, or current heading for stay."""
        if self.goal != self.node:
            yaw = edge_yaw(self.pos_xy, self.node, self.goal)
        else:
            yaw = self.pose[2] if self.pose is not None else 0.0
        gx, gy = self.pos_xy[self.goal]
        return PoseGoal(node_id=self.nid(self.goal), x=float(gx), y=float(gy), yaw=float(yaw),
                        frame_id=self.topo.frame_id, step=self.step + 1)

    # ================================================================ watchdog
    def _check_watchdog(self, now: float) -> List[Command]:
        # no progress means a blocked edge only while odometry keeps coming: without it the robot
        # may be moving fine (or its pose source is down), so hold instead of blaming the edge
        if self.odom_lost:
            return []
        if now - max(self.odom_at, self.phase_since) >= self.cfg.nav_timeout_s:
            self.odom_lost = True
            return [Log('warn', f'odometry lost: no valid pose for {self.cfg.nav_timeout_s:g} s while driving to node '
                                f'{self.nid(self.goal)}: holding (no blocked-edge report) until it returns')]
        v = self.watchdog.check(now)
        if v == WatchdogVerdict.OK:
            return []
        if v == WatchdogVerdict.RESEND:
            return [Log('warn', f'no progress toward node {self.nid(self.goal)} for {self.cfg.nav_timeout_s:g} s:'
                                f' re-sending the goal'), SendGoal(self.goal_pose())]
        out: List[Command] = [Log('warn', f'still no progress toward node {self.nid(self.goal)}: reporting edge '
                                          f'[{self.nid(self.node)}, {self.nid(self.goal)}] blocked and deciding again')]
        self.incidents.watchdog_reports += 1
        self.incidents.watchdog_edge = (self.step, self.nid(self.node), self.nid(self.goal))
        return out + self._goal_edge_blocked('watchdog', now)

    # ================================================================ navigation result
    NAV_FAILURES = ('aborted', 'canceled', 'rejected', 'failed')

    def on_nav_result(self, outcome: NavOutcome, now: float) -> List[Command]:
        """The navigation stack's verdict on a goal (an action backend's result). A failure of the
        goal being driven to along an edge reports that edge blocked now (source 'nav') and decides
        again, without waiting for the watchdog; success changes nothing (arrival is judged from
        odometry, as for every backend); a result for another goal (reached, replaced, or the
        mission is over) is ignored."""
        g = outcome.goal
        if self.phase != Phase.NAVIGATING or g.step != self.step + 1 or g.node_id != self.nid(self.goal):
            return []
        if outcome.ok:
            return []
        if outcome.result not in self.NAV_FAILURES:
            return self._warn('nav_status', f'navigation to node {g.node_id} ended with {outcome.describe()}: '
                              f'left to the watchdog', now)
        if self.goal == self.node:   # a stay: no edge to blame, the robot is at its node
            return self._warn('nav_stay', f'navigation to hold at node {g.node_id} ended {outcome.describe()}', now)
        a, b = self.nid(self.node), self.nid(self.goal)
        out: List[Command] = [Log('warn', f'navigation to node {b} ended {outcome.describe()}: reporting edge '
                                          f'[{a}, {b}] blocked and deciding again')]
        self.incidents.nav_reports += 1
        self.incidents.nav_edge = (self.step, a, b, outcome.describe())
        return out + self._goal_edge_blocked('nav', now)

    def _goal_edge_blocked(self, source: str, now: float) -> List[Command]:
        """Report the edge toward the current goal blocked (``source``: who found out) and decide again."""
        out: List[Command] = []
        k = self.kn.edge_id(self.node, self.goal)
        if k is not None:
            changed, out = self._apply_edge(k, EdgeStatus.BLOCKED, source, now, self.me)
            if changed:
                out.append(Publish(self._edge_msg(k, EdgeStatus.BLOCKED, now, source)))
        return out + self._decide_again(now)

    def _decide_again(self, now: float) -> List[Command]:
        """Give up the current goal and decide again at the same step, from our node."""
        self.watchdog.stop()
        self.goal = self.node
        self.phase, self.phase_since = Phase.WAITING, now
        return self._try_decide(now)

    def shutdown_messages(self, now: float) -> List[Command]:
        """Sent on a clean shutdown: teammates stop waiting for us."""
        return [Publish(self._state_msg(now, 'done', alive=False))]


# --------------------------------------------------------------------------- knowledge + policy
class RuntimeKnowledge:
    """The team knowledge of one planner, kept with THE SAME code as the environment
    (:class:`stage_planner.core.env.TeamKnowledge`), plus the policy that decides on it.

    Reveals arrive one message at a time; they are buffered (``pending``) and applied together when
    the step is complete (:meth:`sync`), exactly like the environment applies one step's reveals
    (this matters for the Eq. 5 drop sets). ``status [E]`` is the running view including pending
    reveals; ``belief [n]`` is the belief of the last synced step.
    """

    def __init__(self, topo: TopoMap, policy, seed: int = 0):
        self.static = MapStatic.from_topo(topo)
        self.policy = policy
        self.rng = np.random.default_rng(seed)
        self.tk = None                                   # env.TeamKnowledge, created at the first sync
        self.status = self.static.initial_status()       # [E]
        self.pending: Dict[int, bool] = {}               # edge row -> passable, not yet in tk

    @property
    def belief(self) -> np.ndarray:
        return self.tk.belief if self.tk is not None else self.static.target_prior

    def edge_id(self, a: int, b: int) -> Optional[int]:
        return self.static.edge_row(a, b)

    def action_nodes(self, v: int) -> np.ndarray:
        """``[A]`` node of each action slot from dense node v."""
        return self.static.action_nodes(np.asarray([v]))[0]

    def apply(self, k: int, status: EdgeStatus) -> None:
        self.status[k] = int(status)
        self.pending[k] = status == EdgeStatus.PASSABLE

    def sync(self, nodes: np.ndarray, step: int) -> None:
        """Bring the environment knowledge to ``step`` with team positions ``nodes [N]``."""
        rev = sorted(self.pending.items())
        self.pending = {}
        if self.tk is None:
            self.tk = TeamKnowledge(self.static, nodes, rev)
            self.tk.k.t[0] = step          # a fresh start at step > 0 (restart without record)
        elif self.tk.t < step:
            while self.tk.t < step - 1:   # only after a restart without record: approximate
                self.tk.apply_step(nodes)
            self.tk.apply_step(nodes, rev)
        else:
            self.tk.apply_reveals(rev)     # re-decision at the same step (watchdog)
        self.status = self.tk.status.copy()

    def warm_up(self, nodes: np.ndarray) -> None:
        """One throw-away decision on a scratch copy of the start knowledge: lazy initialisation in
        the policy (torch kernels, allocator) happens at start-up, not in the first real decision."""
        self.policy.act(TeamKnowledge(self.static, nodes, []).observation(), np.random.default_rng(0), greedy=True)

    def decide(self, nodes: np.ndarray, step: int, me: int) -> int:
        """Sync to ``step`` and return robot ``me``'s action slot (policy on B = 1, greedy)."""
        self.sync(nodes, step)
        slots = np.asarray(self.policy.act(self.tk.observation(), self.rng, greedy=True))
        return int(slots.reshape(-1)[me])

    def record(self) -> dict:
        """JSON-able knowledge for a restart (exact: includes belief and mediators)."""
        rec = {'status': self.status.tolist(), 'pending': [[k, v] for k, v in self.pending.items()]}
        if self.tk is not None:
            k = self.tk.k
            rec.update(t=int(k.t[0]), positions=k.positions[0].tolist(), belief=k.belief[0].tolist(),
                       tk_status=k.status[0].tolist(), mediators=np.flatnonzero(k.mediators[0].ravel()).tolist())
        return rec

    def restore(self, rec: dict) -> None:
        st = np.asarray(rec.get('status', []), dtype=np.int8)
        if st.shape != self.status.shape:
            return
        self.status = st
        self.pending = {int(k): bool(v) for k, v in rec.get('pending', [])}
        if 'tk_status' in rec:
            tk = TeamKnowledge(self.static, rec['positions'], [])
            k = tk.k
            k.t[0] = rec['t']
            k.belief[0] = np.asarray(rec['belief'], dtype=np.float64)
            init = self.static.initial_status()
            rows = [(e, s == int(EdgeStatus.PASSABLE)) for e, s in enumerate(rec['tk_status']) if s != init[e]]
            tk.apply_reveals(rows)
            med = np.zeros(k.mediators[0].size, bool)
            med[np.asarray(rec['mediators'], dtype=np.int64)] = True
            k.mediators[0] = med.reshape(k.mediators[0].shape)
            k.belief[0] = np.asarray(rec['belief'], dtype=np.float64)   # apply_reveals does not touch it
            self.tk = tk
