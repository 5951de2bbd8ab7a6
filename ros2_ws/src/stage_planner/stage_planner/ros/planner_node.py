"""``stage-planner``: one robot's STAGE planner on ROS 2 (thin adapter over :mod:`.planner_core`).

Run one per robot, in namespace ``/<robot>``::

    python -m stage_planner.ros.planner_node --ros-args -r __ns:=/robot1 \\
        --params-file config/planner.yaml -p robot:=robot1 -p policy:=policies/simple_case/p05.pt

Topics: subscribes ``/<robot>/odom`` (nav_msgs/Odometry; its pose is taken in the map frame -- the
sim publishes odom == map), ``/<robot>/edge_probe`` and the shared ``/stage/*`` topics (raw JSON
strings, validated by the core); publishes ``/<robot>/goal_pose`` (geometry_msgs/PoseStamped, frame
``map``, yaw along the edge), ``/stage/robot_state`` and ``/stage/edge_status``. Parameters:
:data:`stage_planner.runtime.parameters.PARAMETERS` (typed, described, ranged; defaults from the installed
``config/planner.yaml``; the timeouts may be changed while running, the rest are read at start-up).
Every second of wall time it publishes its health (:mod:`stage_planner.runtime.health`) on
``/diagnostics`` (diagnostic_msgs/DiagnosticArray). Time: every time given to the core, and so every
timeout, is the node clock's; with ``use_sim_time:=true`` that is the sim's ``/clock``, and inputs
that arrive before the first ``/clock`` are held (the latest odometry only) and handed to the core
when it comes, so a planner started before the simulator begins at the sim's time.
Lifecycle (a managed node, as Nav2's servers are; ``~/change_state`` and ``~/get_state``, or
``stage-lifecycle``): *configure* validates the parameters, loads the map and the policy and creates
the goal backend, topics and timers; *activate* starts deciding; *deactivate* holds (no new goals:
the robot finishes the edge it is on and stays at that node; heartbeats and reveals go on, so a
lockstep team waits for it); *cleanup* drops everything configure made; *shutdown* sends the last
words and ends the process. With ``autostart`` (default true) the node configures and activates
itself at start-up; with ``autostart:=false`` it waits unconfigured, and a failed configure is
logged and reported on ``/diagnostics`` (the node stays up to be configured again).
With autostart, a bad map / policy / parameter (or an unknown parameter name) prints ONE line
on stderr and exits 2. Own progress is saved to ``state_file`` after every change (restart resume).
SIGINT ends the spin with the context still valid: the planner's last words (latency summary, a
final RobotState with alive=false) still go out; SIGTERM shuts the context down at once.
"""
from __future__ import annotations

import json
import os
import sys
import time
import traceback
from typing import Callable, List, Optional

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.action import ActionClient
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from stage_msgs_py import topics
from stage_msgs_py.health import PERIOD_S as HEALTH_PERIOD_S
from stage_msgs_py.node_runner import MissionConflict, bad_ros_args, fail
from stage_msgs_py.qos import command_qos, sensor_qos, shared_state_qos
from stage_msgs_py.ros import (DiagnosticsPublisher, interrupt_on_sigint, make_publisher, sigint_ignored,
                              stopped_meanwhile)

from stage_planner.registry import policy_file
from stage_planner.runtime.arrival import quaternion_from_yaw, yaw_from_quaternion
from stage_planner.runtime.health import clock_health, lifecycle_health
from stage_planner.runtime.goal_backend import ActionGoals, GoalBackend, NavOutcome, PoseGoal, make_backend
from stage_planner.runtime.parameters import (PARAMETERS, SPECS, ConfigError, ParamSpec, PlannerConfig,
                                               from_mapping, unknown_names)
from stage_planner.runtime.planner_config import load_map_for, load_policy_spec
from stage_planner.runtime.planner_core import Fatal, Log, Phase, PlannerCore, Publish, RuntimeKnowledge, SendGoal

NODE_NAME = 'stage_planner'


def default_state_file(robot: str) -> str:
    home = os.environ.get('ROS_HOME') or os.path.join(os.path.expanduser('~'), '.ros')
    return os.path.join(home, 'stage_planner', f'{robot}.json')


def read_resume(path: str, max_age_s: float, now: float) -> Optional[dict]:
    """The saved record if present, recent, and of a mission still running; else None."""
    try:
        with open(path, 'r', encoding='utf-8') as f:
            rec = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or now - float(rec.get('saved', 0)) > max_age_s:
        return None
    if rec.get('phase') in (Phase.HOLDING.value, Phase.DONE.value):
        return None
    return rec


def pose_stamped(g: PoseGoal, stamp) -> PoseStamped:
    m = PoseStamped()
    m.header.frame_id = g.frame_id
    m.header.stamp = stamp
    m.pose.position.x, m.pose.position.y = g.x, g.y
    qx, qy, qz, qw = quaternion_from_yaw(g.yaw)
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = qx, qy, qz, qw
    return m


class NavigateToPoseBackend(GoalBackend):
    """Goals as Nav2 ``NavigateToPose`` actions on ``/<robot>/navigate_to_pose`` (a new goal
    replaces the previous one, as Nav2 preempts). Needs nav2_msgs.

    Reads the goal response, feedback and result as Nav2's ``BasicNavigator`` does (bookkeeping in
    :class:`~stage_planner.runtime.goal_backend.ActionGoals`): a rejected goal is sent once more;
    the outcome of the current goal (succeeded / aborted / canceled / rejected twice / a failure
    error code) goes to ``on_outcome``. With no server, one throttled warning per period and
    progress is left to the planner's odometry watchdog."""

    name = 'navigate_to_pose'
    WARN_PERIOD_S = 30.0

    def __init__(self, node: Node, robot: str, on_outcome: Callable[[NavOutcome], None]):
        try:
            from nav2_msgs.action import NavigateToPose
        except ImportError:
            raise ConfigError('parameter goal_backend: navigate_to_pose needs nav2_msgs, which is not installed '
                              '(use pose_topic)') from None
        self._node, self._type = node, NavigateToPose
        self.action = f'/{robot}/navigate_to_pose'
        self.client = ActionClient(node, NavigateToPose, self.action)
        self.goals = ActionGoals(on_outcome)
        self._handle = None
        self._cancel_on_accept: Optional[int] = None
        self.feedback = None        # the latest NavigateToPose feedback of the current goal

    def send(self, goal: PoseGoal, retry_of: Optional[int] = None) -> None:
        if not self.client.server_is_ready():
            self._node.get_logger().warning(
                f'no NavigateToPose action server on {self.action}: goal node {goal.node_id} sent without '
                f'confirmation; progress is judged by the odometry watchdog only',
                throttle_duration_sec=self.WARN_PERIOD_S)
        token = self.goals.sent(goal, retry_of)
        self._handle, self.feedback = None, None
        msg = self._type.Goal()
        msg.pose = pose_stamped(goal, self._node.get_clock().now().to_msg())
        fut = self.client.send_goal_async(msg, feedback_callback=lambda fb, t=token: self._on_feedback(t, fb))
        fut.add_done_callback(lambda f, t=token: self._on_response(t, f))

    def _on_response(self, token: int, fut) -> None:
        handle = fut.result()
        if token != self.goals.current:
            if token == self._cancel_on_accept and handle is not None and handle.accepted:
                handle.cancel_goal_async()   # cancelled by us before the server answered
            return
        if handle is None or not handle.accepted:
            goal = self.goals.goals[token]
            if self.goals.rejected(token):
                self._node.get_logger().warning(f'NavigateToPose goal node {goal.node_id} rejected: sending it once more')
                self.send(goal, retry_of=token)
            return
        self._handle = handle
        handle.get_result_async().add_done_callback(lambda f, t=token: self._on_result(t, f))

    def _on_feedback(self, token: int, msg) -> None:
        if token == self.goals.current:
            self.feedback = msg.feedback

    def _on_result(self, token: int, fut) -> None:
        res = fut.result()
        if res is not None:
            self.goals.finished(token, res.status, res.result)

    def cancel(self) -> None:
        if self._handle is not None:
            self._handle.cancel_goal_async()
        else:
            self._cancel_on_accept = self.goals.current
        self.goals.cancelled()


ROS_OWN_PARAMETERS = ('use_sim_time', 'start_type_description_service')
_ROS_TYPE = {str: ParameterType.PARAMETER_STRING, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, bool: ParameterType.PARAMETER_BOOL}
_ROS_TYPE_NAME = {str: 'a string', int: 'an integer', float: 'a double (e.g. 20.0)', bool: 'a bool (true / false)'}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of one planner parameter: type, description, range, read-only unless live."""
    d = ParameterDescriptor(name=spec.name, type=_ROS_TYPE[spec.type], description=spec.description,
                            additional_constraints=spec.constraint(), read_only=not spec.live)
    if spec.low is not None and spec.type is float:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=sys.float_info.max)]
    elif spec.low is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=2 ** 63 - 1, step=1)]
    return d


def declare_error(spec: ParamSpec, e: Exception) -> str:
    """One line for a refused override of ``spec`` (rclpy's messages span lines and name no fix)."""
    if type(e).__name__ == 'InvalidParameterTypeException':
        return f'parameter {spec.name}: must be {_ROS_TYPE_NAME[spec.type]}'
    if type(e).__name__ == 'InvalidParameterValueException' and spec.constraint():
        return f'parameter {spec.name}: must be {spec.constraint()}'
    return f'parameter {spec.name}: {str(e).splitlines()[0] if str(e) else type(e).__name__}'


class PlannerNode(LifecycleNode):
    """One robot's planner, a managed (lifecycle) node (the transitions: the module docstring).

    Parameters are declared on construction (a value of the wrong type, or an unknown name, raises
    one of ``START_ERRORS``, one line); the rest is done by the transitions. With ``autostart`` (the
    default) the node configures and activates itself on construction and a failed configure raises
    one of ``START_ERRORS`` too; without it a failed configure logs its reason, reports it on
    ``/diagnostics`` (``lifecycle`` ERROR) and leaves the node unconfigured, to be configured again.
    ``node_kwargs`` go to ``rclpy.node.Node`` (e.g. ``cli_args``)."""

    PROG = 'stage-planner'
    START_ERRORS = (ConfigError,)

    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        for spec in PARAMETERS:
            try:
                self.declare_parameter(spec.name, getattr(PlannerConfig, spec.name), descriptor(spec))
            except Exception as e:  # noqa: BLE001 -- rclpy raises several types for a bad override
                raise ConfigError(declare_error(spec, e)) from None
        # an override nobody declared is a typo (or a parameter of another node): refuse it
        unknown_names(n for n in self._parameter_overrides if n not in SPECS and n not in ROS_OWN_PARAMETERS
                      and not n.startswith('qos_overrides.'))
        self.autostart = bool(self.get_parameter('autostart').value)
        self.cfg: Optional[PlannerConfig] = None      # the validated parameters, from configure on
        self.core: Optional[PlannerCore] = None
        self.configure_error: Optional[str] = None    # why the last configure failed
        self._active = False
        self._entities: list = []                     # what configure created and cleanup destroys
        self._goodbye_said = False
        self.conflict = False                         # another mission is live on the domain: stopping
        self.finalized = False                        # the shutdown transition ran: main stops spinning
        self.decision_ms: List[float] = []
        self.sim_time = bool(self.get_parameter('use_sim_time').value)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._clock_seen = (None, self._steady.now().nanoseconds)   # (last reading, steady ns it changed)
        self.diagnostics = DiagnosticsPublisher(self, self.get_parameter('robot').value or NODE_NAME)
        # wall-paced and in every state: the health report must go on when the sim clock stops
        self.health_timer = self.create_timer(HEALTH_PERIOD_S, self._publish_health, clock=self._steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if self.autostart:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise ConfigError(self.configure_error)
            self.trigger_activate()

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._configure()
        except ConfigError as e:
            self._drop_entities()
            self.configure_error = str(e)
            if not self.autostart:     # with autostart the constructor raises it: one line, exit 2
                self.get_logger().error(f'configure failed: {e}')
            return TransitionCallbackReturn.FAILURE
        except Exception as e:  # noqa: BLE001 -- rclpy would swallow it without a word
            self._drop_entities()
            self.configure_error = f'{type(e).__name__}: {e}'
            self.get_logger().error(f'configure failed:\n{traceback.format_exc()}')
            return TransitionCallbackReturn.FAILURE
        self.configure_error = None
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = True
        self._feed(lambda now: self.core.set_paused(False, now))
        self.get_logger().info('active: deciding' + (f' (step {self.core.step})' if self.core is not None else ''))
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._feed(lambda now: self.core.set_paused(True, now))
        self.get_logger().info('inactive: holding, no new goals' + (f' (step {self.core.step}, '
                               f'{self.core.phase.value})' if self.core is not None else ''))
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._drop_entities()
        self.core, self.cfg = None, None
        self.get_logger().info('cleaned up: unconfigured')
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.shutdown()
        self.finalized = True
        return TransitionCallbackReturn.SUCCESS

    def _own(self, entity):
        """``entity`` (publisher, subscription, timer, action client), destroyed on cleanup."""
        self._entities.append(entity)
        return entity

    def _drop_entities(self) -> None:
        for e in reversed(self._entities):
            if hasattr(e, 'destroy'):          # action client
                e.destroy()
            elif hasattr(e, 'timer_period_ns'):
                self.destroy_timer(e)
            elif hasattr(e, 'msg_type') and hasattr(e, 'callback'):
                self.destroy_subscription(e)
            else:
                self.destroy_publisher(e)
        self._entities = []

    def _configure(self) -> None:
        """Validate the parameters, load map and policy, create the backend, topics and timers."""
        self.cfg = from_mapping({spec.name: self.get_parameter(spec.name).value for spec in PARAMETERS})
        self.topo = load_map_for(self.cfg)
        self.policy = load_policy_spec(self.cfg.policy, self.topo, self.cfg.lookahead_samples)
        if 'torch' in sys.modules:   # B = 1 inference gains nothing from threads; N planners share the cores
            sys.modules['torch'].set_num_threads(1)
        self.state_file = self.cfg.state_file or default_state_file(self.cfg.robot)
        # before any log line: a backend that cannot start is a one-line error too
        self.goal_pub = self._own(self.create_publisher(PoseStamped, topics.goal_pose(self.cfg.robot), command_qos()))
        self.backend = (NavigateToPoseBackend(self, self.cfg.robot, self._on_nav_outcome)
                        if self.cfg.goal_backend == 'navigate_to_pose'
                        else make_backend(self.cfg.goal_backend, self._publish_goal))
        if getattr(self.backend, 'client', None) is not None:
            self._own(self.backend.client)
        self._start()

    def _on_set_parameters(self, params) -> SetParametersResult:
        """A live change (the read-only ones rclpy refuses itself): validated as at start-up."""
        try:
            if self.cfg is None:    # unconfigured: each value on its own (configure validates them together)
                for p in params:
                    if p.name in SPECS:
                        SPECS[p.name].check(p.value)
                return SetParametersResult(successful=True)
            cfg = from_mapping({p.name: p.value for p in params if p.name in SPECS}, base=self.cfg)
        except ConfigError as e:
            return SetParametersResult(successful=False, reason=str(e))
        self.cfg = cfg
        if self.core is not None:
            self.core.reconfigure(cfg)
        self.get_logger().info(cfg.log_line())
        return SetParametersResult(successful=True)

    def _now(self) -> Optional[float]:
        """The node clock in seconds, the time base of every core input and timeout; None under
        ``use_sim_time`` before the first ``/clock``."""
        clock = self.get_clock()
        ns = clock.now().nanoseconds
        return None if ns == 0 and clock.ros_time_is_active else ns * 1e-9

    def _feed(self, call: Callable[[float], list]) -> None:
        """Hand one input to the core at the clock's time (held while there is no clock yet)."""
        if self.conflict:
            return
        now = self._now()
        if now is None:
            self._held.append(call)
            return
        if self.core is None:
            self._make_core(now)
        self._run(call(now))

    def _make_core(self, now: float) -> None:
        self.core = PlannerCore(self.topo, self.cfg, self.kn, now, resume=self._resume)
        self.core.paused = not self._active
        held, self._held = self._held, []
        if self._held_odom is not None:
            held.append(self._held_odom)
            self._held_odom = None
        for call in held:
            self._run(call(now))

    def _start(self) -> None:
        cfg, topo = self.cfg, self.topo
        log = self.get_logger()
        log.info(cfg.log_line())
        # the record outlives this process and its clock: its age is judged in wall time
        resume = read_resume(self.state_file, cfg.resume_max_age_s, time.time())
        self.kn = RuntimeKnowledge(topo, self.policy, cfg.seed)
        t0 = time.perf_counter()
        self.kn.warm_up(topo.robot_start_indices())
        log.info(f'policy warm-up decision took {(time.perf_counter() - t0) * 1e3:.1f} ms')
        # the core starts at the first reading of the clock (under use_sim_time, the first /clock)
        self.core: Optional[PlannerCore] = None
        self._resume = resume
        self._held: List[Callable[[float], list]] = []   # inputs that came before the clock
        self._held_odom: Optional[Callable[[float], list]] = None
        self.edge_pub = self._own(make_publisher(self, 'edge_status'))
        self.state_pub = self._own(make_publisher(self, 'robot_state'))
        self._own(self.create_subscription(Odometry, topics.odom(cfg.robot), self._on_odom, sensor_qos()))
        self._own(self.create_subscription(String, topics.edge_probe(cfg.robot), self._on_probe, shared_state_qos()))
        for kind, topic in topics.KIND_TOPICS.items():
            self._own(self.create_subscription(String, topic, self._shared_cb(kind), shared_state_qos()))
        self._own(self.create_timer(cfg.decision_period_s, self._on_timer))
        self._saved = None
        self._goal_sent_at = None
        self._cancelled = False
        checkpoint = policy_file(cfg.policy)
        self.policy_label = getattr(self.policy, 'name', cfg.policy) + (f' ({checkpoint})' if checkpoint else '')
        log.info(f'planner for {cfg.robot} on map {topo.name!r} ({topo.num_nodes} nodes, team '
                 f'{", ".join(topo.robot_names)}; {topo.source}), policy {self.policy_label!r}, '
                 f'timing {cfg.timing}, state file {self.state_file}'
                 + (f', resume record at step {resume.get("step")}' if resume else '')
                 + (', on the sim clock (use_sim_time)' if self.sim_time else ''))
        now = self._now()
        if now is not None:
            self._make_core(now)

    # ------------------------------------------------------------------ inputs
    def _shared_cb(self, kind: str):
        def cb(msg: String):
            self._feed(lambda now: self.core.on_text(kind, msg.data, now))
        return cb

    def _on_probe(self, msg: String) -> None:
        self._feed(lambda now: self.core.on_probe_text(msg.data, now))

    def _on_odom(self, msg: Odometry) -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        yaw = yaw_from_quaternion(q.z, q.w, q.x, q.y)
        st = msg.header.stamp
        call = (lambda now, x=float(p.x), y=float(p.y), stamp=st.sec + st.nanosec * 1e-9:
                self.core.on_odom(x, y, yaw, now, stamp=stamp))
        if self._now() is None:
            self._held_odom = call     # only the latest pose matters
            return
        self._goal_sent_at = None
        self._feed(call)
        if self._goal_sent_at is not None:
            # odometry received -> goal_pose published (the decision included; logging and the
            # state file come after the goal)
            ms = (self._goal_sent_at - t0) * 1e3
            self.decision_ms.append(ms)
            cpu = (self._goal_cpu_at - c0) * 1e3      # wall minus cpu = time preempted by other processes
            self.get_logger().info(f'decision latency {ms:.2f} ms (odometry -> goal_pose; cpu {cpu:.2f} ms)')

    def _on_nav_outcome(self, outcome: NavOutcome) -> None:
        self._feed(lambda now: self.core.on_nav_result(outcome, now))

    def _on_timer(self) -> None:
        self._feed(lambda now: self.core.tick(now))

    def _publish_health(self) -> None:
        now, steady = self._now(), self._steady.now().nanoseconds
        if now != self._clock_seen[0]:
            self._clock_seen = (now, steady)
        reports = [lifecycle_health(self._state_machine.current_state[1], self.configure_error),
                   clock_health(self.sim_time, now, (steady - self._clock_seen[1]) * 1e-9)]
        if self.core is not None:
            last = self.decision_ms[-1] if self.decision_ms else None
            reports = self.core.health(now, last, self.policy_label) + reports
        self.diagnostics.publish(reports)

    # ------------------------------------------------------------------ outputs
    def _publish_goal(self, g: PoseGoal) -> None:
        self.goal_pub.publish(pose_stamped(g, self.get_clock().now().to_msg()))

    def _run(self, cmds) -> None:
        log = self.get_logger()
        for c in cmds:
            if isinstance(c, SendGoal):
                self.backend.send(c.goal)
                self._goal_sent_at, self._goal_cpu_at = time.perf_counter(), time.thread_time()
                log.info(f'step {c.goal.step}: goal node {c.goal.node_id} ({c.goal.x:.2f}, {c.goal.y:.2f}, '
                         f'yaw {c.goal.yaw:.2f})')
            elif isinstance(c, Publish):
                (self.edge_pub if c.msg.KIND == 'edge_status' else self.state_pub).publish(c.msg)
            elif isinstance(c, Fatal):
                self.conflict = True           # nothing more goes to the core (the last words' spins)
                raise MissionConflict(self.PROG, f'{self.cfg.robot}/{NODE_NAME}', c.text)
            elif isinstance(c, Log):   # one call site per severity (rclpy requires it)
                if c.level == 'info':
                    log.info(c.text)
                elif c.level == 'warn':
                    log.warning(c.text)
                else:
                    log.error(c.text)
        if cmds and self.core is not None:
            self._save()
            if self.core.phase in (Phase.HOLDING, Phase.DONE) and not self._cancelled:
                self._cancelled = True
                self.backend.cancel()

    def _save(self) -> None:
        key = (self.core.step, self.core.node, self.core.phase, len(self.core.kn.pending),
               self.core.kn.status.tobytes())
        if key == self._saved or self.core.phase == Phase.INIT:
            return
        self._saved = key
        rec = self.core.resume_record()
        rec['saved'] = time.time()   # wall time: read back by a later process (read_resume)
        try:
            os.makedirs(os.path.dirname(self.state_file) or '.', exist_ok=True)
            tmp = self.state_file + '.tmp'
            with open(tmp, 'w', encoding='utf-8') as f:
                json.dump(rec, f)
            os.replace(tmp, self.state_file)   # atomic: a SIGKILL never leaves half a record
        except OSError as e:
            self.get_logger().warning(f'cannot save state file {self.state_file}: {e}', throttle_duration_sec=10.0)

    def latency_summary(self) -> str:
        d = np.asarray(self.decision_ms)
        if not len(d):
            return 'decision latency: no odometry-triggered decisions'
        return (f'decision latency over {len(d)} odometry-triggered decisions: median {np.median(d):.2f} ms, '
                f'p99 {np.percentile(d, 99):.2f} ms, max {d.max():.2f} ms')

    def shutdown(self) -> None:
        """The last words, once: the latency summary, a final RobotState with alive=false."""
        if self._goodbye_said:
            return
        self._goodbye_said = True
        try:
            self.get_logger().info(self.latency_summary())
        except Exception:  # noqa: BLE001
            pass
        try:
            now = self._now()
            if self.core is not None and now is not None:
                self._run(self.core.shutdown_messages(now))
        except Exception:  # noqa: BLE001 -- the context may already be shut down
            pass

    def last_words(self, executor=None) -> None:
        """:meth:`shutdown` (latency summary, final RobotState alive=false), then a few spins of
        ``executor`` (the one hosting this node; default rclpy's global one) to let them go out."""
        self.shutdown()
        for _ in range(3):
            if not self.context.ok():
                break
            if executor is None:
                rclpy.spin_once(self, timeout_sec=0.05)
            else:
                executor.spin_once(timeout_sec=0.05)


def main(args: Optional[List[str]] = None) -> int:
    """``stage-planner`` (``args``: the command line, default ``sys.argv``); returns the exit code."""
    try:
        # rclpy handles SIGTERM only: SIGINT stays Python's KeyboardInterrupt (even if the parent
        # ignored it) and leaves the context valid for the last words
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.SIGTERM)
    except Exception as e:  # noqa: BLE001 -- e.g. a malformed --ros-args or params file
        return fail(PlannerNode.PROG, bad_ros_args(e))
    # the executor exists before SIGINT can arrive: one interrupted half-way through its creation
    # would never be shut down and its guard condition would fail at interpreter exit
    rclpy.get_global_executor()
    interrupt_on_sigint()
    node = None
    try:
        node = PlannerNode()
        while not node.finalized:     # the shutdown transition ends the process, as Nav2's servers do
            rclpy.spin_once(node, timeout_sec=0.1)
    except PlannerNode.START_ERRORS as e:
        return fail(PlannerNode.PROG, str(e))
    except MissionConflict as e:    # a refused start too (exit 2): a restart would meet the same mission
        return fail(e.prog, str(e))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if not stopped_meanwhile():
            raise
    finally:
        with sigint_ignored():
            if node is not None:
                node.last_words()
                node.destroy_node()
            rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
