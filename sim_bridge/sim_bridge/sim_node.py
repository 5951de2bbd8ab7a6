"""``sim-bridge``: the headless STAGE simulator on ROS 2 (thin adapter over :mod:`.sim_core`).

    python -m sim_bridge.sim_node --ros-args -p map:=simple_case \\
        -p scenario:=sim_bridge/config/simple_blocked.yaml -p time_scale:=20.0 -p out_dir:=/tmp/run

Publishes ``/<robot>/odom`` (nav_msgs/Odometry, frame ``odom`` -> ``base_link``; odom == map, so the
planners use the pose as a map pose), ``/<robot>/edge_probe`` (true statuses at the robot's node, or at its goal once within the
arrival radius -- published before the odometry of the same tick),
``/stage/target_found`` and ``/stage/mission_status``; subscribes ``/<robot>/goal_pose`` and
``/stage/robot_state``. Publishes its health on ``/diagnostics`` every second (real-time factor,
robots counted gone: :meth:`.sim_core.SimCore.health`). Time: the sim clock starts at 0 (once the
team is connected) and advances ``time_scale`` x wall time at every tick, by at most
``MAX_TICK_GAP`` tick periods (a stalled process slows the sim clock, as a stepped simulator's
does, instead of jumping it), and not at all while a planner is behind it (``max_planner_lag_s``,
:meth:`.sim_core.SimCore.hold_for`: on a loaded machine the mission slows down instead of the
planners' timeouts firing for time they did not see); it is published on ``/clock`` (rosgraph_msgs/Clock) before
the tick's other messages, and stamps every message, the bag's records and ``robot_timeout_s``, so
nodes started with ``use_sim_time:=true`` run on it (the publish rates -- ``odom_rate_hz``,
``probe_period_s``, ``mission_period_s``, health -- stay wall-clock: they pace this process).
Records every STAGE topic, the map server's markers and ``/diagnostics`` to ``out_dir/bag`` (rosbag2,
MCAP; replayable in RViz or Foxglove) and the episode to ``out_dir/episode.jsonl``. Both survive a crash: the bag is flushed every ``FLUSH_PERIOD_S`` (a bag
left unclosed is made readable by :func:`sim_bridge.bag_writer.repair_bag`, which ``read_bag`` runs)
and the log is written line by line; SIGINT (which only ends the spin) and SIGTERM close both
(the log's end record, the bag's summary and metadata).
A bad map / scenario / parameter prints ONE line on stderr and exits 2.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import sys
import time
from typing import List, Optional

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from stage_msgs_py import topics
from stage_msgs_py.codec import MessageError, check_against_map, from_json, same_mission
from stage_msgs_py.node_runner import MissionConflict, bad_ros_args, fail
from stage_msgs_py.health import PERIOD_S as HEALTH_PERIOD_S
from stage_msgs_py.qos import clock_qos, command_qos, diagnostics_qos, map_qos, markers_qos, sensor_qos, shared_state_qos
from stage_msgs_py.ros import DiagnosticsPublisher, make_publisher, stopped_meanwhile
from topo_map.loader import MapError, load_map, overrides_from_params

from sim_bridge.bag_writer import FLUSH_PERIOD_S, BagWriter, of_other_mission
from sim_bridge.sim_core import ScenarioError, SimConfig, SimCore, load_scenario, validate_config

NODE_NAME = 'sim_bridge'
MAX_TICK_GAP = 5   # tick periods of wall time one tick may advance the sim clock by at most


def read_config(node: Node) -> SimConfig:
    values = {}
    for f in dataclasses.fields(SimConfig):
        try:
            node.declare_parameter(f.name, f.default, ParameterDescriptor(dynamic_typing=True))
            v = node.get_parameter(f.name).value
        except Exception as e:  # noqa: BLE001
            raise ScenarioError(f'parameter {f.name}: {str(e).splitlines()[0] if str(e) else type(e).__name__}') from None
        if isinstance(f.default, float) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if type(v) is not type(f.default):
            raise ScenarioError(f'parameter {f.name}: must be {type(f.default).__name__}, got {v!r}')
        values[f.name] = v
    return validate_config(SimConfig(**values))


class SimNode(Node):
    """The simulator, started on construction (a bad parameter, map or scenario raises one of
    ``START_ERRORS``, one line). :meth:`close` writes the episode log's end and closes the bag.
    ``node_kwargs`` go to ``rclpy.node.Node`` (e.g. ``cli_args``)."""

    PROG = 'sim-bridge'
    START_ERRORS = (ScenarioError,)
    STATE_WARN_PERIOD_S = 2.0   # wall seconds between 'ignored robot_state' lines: a flood stays a few lines

    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        self.cfg = read_config(self)
        ov = overrides_from_params(self.cfg.passable_prob, self.cfg.num_robots, self.cfg.horizon)
        try:
            self.topo = load_map(self.cfg.map, ov if ov.any() else None)
        except MapError as e:
            raise ScenarioError(f'parameter map: {e}') from None
        self.scenario = load_scenario(self.cfg.scenario, self.topo)
        self._start()

    def _start(self) -> None:
        cfg, topo = self.cfg, self.topo
        self.get_logger().info(cfg.log_line())
        now = time.time()
        self.clock_s = 0.0                 # the sim clock (s): what /clock publishes
        self.sim = SimCore(topo, self.scenario, cfg, self.clock_s)
        self.bag = None
        self.log_file = None
        if cfg.out_dir:
            os.makedirs(cfg.out_dir, exist_ok=True)
            # one episode; line-buffered: every finished line is on disk even if the process is killed
            self.log_file = open(os.path.join(cfg.out_dir, 'episode.jsonl'), 'w', encoding='utf-8', buffering=1)
            if cfg.record_bag:
                path = os.path.join(cfg.out_dir, 'bag')
                if os.path.exists(path):
                    path = os.path.join(cfg.out_dir, f'bag_{int(now)}')
                self.bag = BagWriter(path)
        self.logged = 0
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, clock_qos())
        self.odom_pubs = {r: self.create_publisher(Odometry, topics.odom(r), sensor_qos()) for r in topo.robot_names}
        self.probe_pubs = {r: make_publisher(self, topics.edge_probe(r)) for r in topo.robot_names}
        self.found_pub = make_publisher(self, 'target_found')
        self.mission_pub = make_publisher(self, 'mission_status')
        self.goal_subs = {r: self.create_subscription(PoseStamped, topics.goal_pose(r), self._goal_cb(r), command_qos())
                          for r in topo.robot_names}
        self.subs = list(self.goal_subs.values())
        self.subs.append(self.create_subscription(String, topics.ROBOT_STATE, self._on_state, shared_state_qos()))
        if cfg.mission_id:
            self.subs.append(self.create_subscription(String, topics.MISSION_STATUS, self._on_mission,
                                                      shared_state_qos()))
        if self.bag is not None:
            self._record_subscriptions()
        self.last_tick = self.last_flush = time.monotonic()
        self.last_probe = {r: -math.inf for r in topo.robot_names}   # wall (monotonic)
        self.probe_node = {r: None for r in topo.robot_names}   # last SimCore.probe_node per robot
        self.last_mission = -math.inf                                # wall (monotonic)
        self.sent_end = False
        self.team_deadline = time.monotonic() + cfg.team_wait_s if cfg.team_wait_s > 0 else None
        self.settle_until = None          # wall (monotonic) time the clock may start once the team is matched
        self._emit(self.sim.initial_messages(self.clock_s))
        self.timer = self.create_timer(1.0 / cfg.odom_rate_hz, self._on_timer)
        self.diagnostics = DiagnosticsPublisher(self, NODE_NAME)
        self.health_timer = self.create_timer(HEALTH_PERIOD_S, self._publish_health)
        truth = self.sim.log[0].get('truth', {})
        self.get_logger().info(f'sim for map {topo.name!r}, robots {", ".join(topo.robot_names)}, target at node '
                               f'{self.sim.nid(self.sim.target)}, truth {truth}, speed {cfg.speed} m/s x{cfg.time_scale}')

    # ---------------------------------------------------------------- recording
    def _record_subscriptions(self) -> None:
        spec = [(t, String, 'std_msgs/msg/String', shared_state_qos()) for t in topics.KIND_TOPICS.values()]
        spec.append((topics.MAP, String, 'std_msgs/msg/String', map_qos()))
        # what RViz / Foxglove show, so a recorded mission replays in either tool
        spec.append((topics.MARKERS, MarkerArray, 'visualization_msgs/msg/MarkerArray', markers_qos()))
        spec.append((topics.DIAGNOSTICS, DiagnosticArray, 'diagnostic_msgs/msg/DiagnosticArray', diagnostics_qos()))
        for r in self.topo.robot_names:
            spec += [(topics.odom(r), Odometry, 'nav_msgs/msg/Odometry', sensor_qos()),
                     (topics.goal_pose(r), PoseStamped, 'geometry_msgs/msg/PoseStamped', command_qos()),
                     (topics.edge_probe(r), String, 'std_msgs/msg/String', shared_state_qos())]
        for topic, typ, name, qos in spec:
            self.subs.append(self.create_subscription(
                typ, topic, lambda data, t=topic, n=name: self._record(t, n, data), qos, raw=True))

    def _record(self, topic: str, msgtype: str, data: bytes) -> None:
        # a second mission on this domain by mistake stays out of this mission's bag
        if msgtype == 'std_msgs/msg/String' and of_other_mission(data, self.cfg.mission_id):
            return
        self.bag.write(topic, msgtype, self._clock_ns(), data)

    # ---------------------------------------------------------------- callbacks
    def _goal_cb(self, robot: str):
        def cb(msg: PoseStamped):
            warn = self.sim.set_goal(robot, msg.pose.position.x, msg.pose.position.y)
            if warn:
                self.get_logger().warning(f'refused goal: {warn}', throttle_duration_sec=2.0)
        return cb

    def _on_state(self, msg: String) -> None:
        try:
            st = from_json(msg.data, 'robot_state')
            if not self._ours(st):
                return
            check_against_map(st, self.topo)        # after the mission: another mission may run another map
        except MessageError as e:
            self.get_logger().warning(f'ignored robot_state: {e}', throttle_duration_sec=self.STATE_WARN_PERIOD_S)
            return
        self._emit(self.sim.on_robot_state(st, self.clock_s))

    def _on_mission(self, msg: String) -> None:
        """Another sim's MissionStatus shows a second mission on this domain (our own comes back here too)."""
        try:
            self._ours(from_json(msg.data, 'mission_status'))
        except MessageError:
            pass

    def _ours(self, msg) -> bool:
        """Whether ``msg`` is of this mission. One of another mission stops the sim before its clock
        starts (nothing simulated yet, no odometry out: one line, exit 2); later it is ignored."""
        if same_mission(msg, self.cfg.mission_id):
            return True
        text = (f'another mission ({msg.mission!r}, heard on its {msg.KIND}) is live on this ROS domain; this is '
                f'mission {self.cfg.mission_id!r}: give each mission its own ROS_DOMAIN_ID')
        if self.team_deadline is not None:
            raise MissionConflict(self.PROG, NODE_NAME, text)
        self.get_logger().warning(f'ignored a {msg.KIND}: {text}', throttle_duration_sec=10.0)
        return False

    def _clock_ns(self) -> int:
        return int(round(self.clock_s * 1e9))

    def _stamp(self):
        return Time(nanoseconds=self._clock_ns()).to_msg()

    def _team_connected(self, wall: float) -> bool:
        """Whether the clock may run: every robot's planner is matched (or ``team_wait_s`` is over), and
        ``team_settle_s`` has passed since, so that another mission's latched messages have arrived
        (a goal_pose publisher of the same name may be that mission's planner)."""
        if self.team_deadline is None:
            return True
        missing = [r for r, sub in self.goal_subs.items() if sub.get_publisher_count() == 0]
        if missing:
            if wall < self.team_deadline:
                return False
            self.get_logger().warning(f'no planner connected for {", ".join(missing)} within team_wait_s '
                                      f'{self.cfg.team_wait_s:g} s: the clock starts without it')
        else:
            if self.settle_until is None:
                self.settle_until = wall + self.cfg.team_settle_s
            if wall < self.settle_until:
                return False
            self.get_logger().info('every robot\'s planner is connected: the clock starts')
        self.team_deadline = None
        return True

    def _on_timer(self) -> None:
        wall = time.monotonic()
        if not self._team_connected(wall):
            # no /clock while the team connects: a sim that is about to refuse (another mission is
            # live on the domain) must not set that mission's clock back to 0
            self.last_tick = wall
            return
        # a stalled process (a loaded machine, SIGSTOP) slows the sim clock instead of jumping it: a
        # jump would move the robots by the whole gap at once and age every timeout of the team
        dt = min(max(0.0, wall - self.last_tick), MAX_TICK_GAP / self.cfg.odom_rate_hz) * self.cfg.time_scale
        self.last_tick = wall
        late = self.sim.hold_for(self.clock_s)
        if late:
            # a planner behind the clock: wait for it (SimCore.hold_for) instead of running away from it
            dt = 0.0
            self.get_logger().info(f'the clock waits for the planner of {", ".join(late)} (its newest robot_state is '
                                   f'more than {self.sim.lag_bound():g} sim s old)', throttle_duration_sec=10.0)
        self.clock_s += dt
        now = self.clock_s
        self.clock_pub.publish(Clock(clock=self._stamp()))
        arrived = self.sim.advance(dt)
        # probes first: a robot that came within the arrival radius this tick gets its probe before
        # (on another topic, so not necessarily received before) the odometry that ends its move
        for r in self.topo.robot_names:
            v = self.sim.probe_node(r)
            fresh = v is not None and v != self.probe_node[r]
            self.probe_node[r] = v
            if fresh or r in arrived or wall - self.last_probe[r] >= self.cfg.probe_period_s:
                self.last_probe[r] = wall
                for p in self.sim.probes(r, now):
                    self.probe_pubs[r].publish(p)
        stamp = self._stamp()
        for r, pub in self.odom_pubs.items():
            x, y, yaw = self.sim.odom(r)
            m = Odometry()
            m.header.stamp, m.header.frame_id, m.child_frame_id = stamp, 'odom', 'base_link'
            m.pose.pose.position.x, m.pose.pose.position.y = x, y
            m.pose.pose.orientation.z, m.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            pub.publish(m)
        self._emit(self.sim.check_liveness(now))
        if wall - self.last_mission >= self.cfg.mission_period_s:
            self._emit([self.sim.mission_status(now)])
        self._write_log()
        if self.bag is not None and wall - self.last_flush >= FLUSH_PERIOD_S:
            self.last_flush = wall
            self.bag.flush()       # what is recorded so far survives a crash of this process

    def _publish_health(self) -> None:
        # wall seconds: the real-time factor is sim per wall second
        self.diagnostics.publish(self.sim.health(time.time()))

    def _emit(self, msgs) -> None:
        for m in msgs:
            if m.KIND == 'target_found':
                self.found_pub.publish(m)
                self.get_logger().info(f'target found by {m.robot} at node {m.node}')
            else:
                self.last_mission = time.monotonic()
                self.mission_pub.publish(m)
                if m.state != 'running' and not self.sent_end:
                    self.sent_end = True
                    self.get_logger().info(f'mission {m.state} at step {m.step}'
                                           + (f', capture time {m.capture_time}' if m.capture_time is not None else ''))
        self._write_log()

    def _write_log(self) -> None:
        if self.log_file is None:
            return
        while self.logged < len(self.sim.log):
            self.log_file.write(json.dumps(self.sim.log[self.logged]) + '\n')
            self.logged += 1
        self.log_file.flush()

    def close(self) -> None:
        if getattr(self, 'log_file', None) is not None:
            self._write_log()
            self.log_file.write(json.dumps({'event': 'end', 'state': self.sim.state,
                                            'capture_time': self.sim.capture_time, 'step': self.sim.t}) + '\n')
            self.log_file.close()
            self.log_file = None
        if getattr(self, 'bag', None) is not None:
            self.bag.close()


def main(args: Optional[List[str]] = None) -> int:
    """``sim-bridge`` (``args``: the command line, default ``sys.argv``); returns the exit code."""
    try:
        # rclpy handles SIGTERM only; SIGINT just ends the spin loop below, so it can never land in
        # the middle of writing a bag record or an episode line (a KeyboardInterrupt could)
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.SIGTERM)
    except Exception as e:  # noqa: BLE001 -- e.g. a malformed --ros-args or params file
        return fail(SimNode.PROG, bad_ros_args(e))
    stop: List[bool] = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    node = None
    try:
        node = SimNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
    except SimNode.START_ERRORS as e:
        return fail(SimNode.PROG, str(e))
    except MissionConflict as e:     # a refused start (exit 2): a restart would meet the same mission
        return fail(e.prog, str(e))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if not stopped_meanwhile():
            raise
    finally:
        if node is not None:
            node.close()            # the episode log's end record, the bag's metadata
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
