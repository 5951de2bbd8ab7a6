"""Thin rclpy adapters over :mod:`stage_msgs_py.codec` (the only rclpy user in this package besides qos.py).

* :func:`encode` / :func:`decode` -- dataclass <-> ``std_msgs/String``.
* :func:`make_publisher` -- a :class:`TypedPublisher` on the right topic with the right QoS;
  ``publish(msg)`` takes a dataclass of that kind.
* :func:`make_subscription` -- a :class:`TypedSubscription` that decodes, validates (optionally
  against a map) and calls ``callback(dataclass)``. A bad payload is dropped: the callback is
  NOT called, one throttled warning is logged, ``rejected`` / ``last_error`` record it.

* :class:`DiagnosticsPublisher` -- publishes a node's :class:`~stage_msgs_py.health.Health`
  reports as one ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` (:func:`diagnostic_array`).

``kind_or_topic`` is a message kind (``'edge_status'`` or the class ``EdgeStatus``: shared topic
``/stage/edge_status``), or a topic name (``'/robot1/edge_probe'``: the kind is inferred for the
STAGE topics, else pass ``kind=``). QoS defaults to :func:`stage_msgs_py.qos.shared_state_qos`.
"""
from __future__ import annotations

import contextlib
import signal
from typing import Callable, Iterable, Optional, Tuple, Type, Union

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import String

from . import topics
from .codec import Message, MessageError, check_against_map, from_json, kind_name, same_mission, to_json
from .health import Health
from .qos import diagnostics_qos, shared_state_qos

WARN_THROTTLE_SEC = 5.0

KindOrTopic = Union[str, Type]


def encode(msg: Message) -> String:
    out = String()
    out.data = to_json(msg)
    return out


def decode(string_msg: String, kind: KindOrTopic) -> Message:
    """Parse and validate ``string_msg.data`` as ``kind``. Raises :class:`MessageError`."""
    return from_json(getattr(string_msg, 'data', string_msg), kind)


def resolve(kind_or_topic: KindOrTopic, kind: Optional[KindOrTopic] = None) -> Tuple[str, str]:
    """``(topic, kind name)`` for a kind or a topic (see module doc). Raises ValueError (one line)."""
    if isinstance(kind_or_topic, str) and kind_or_topic.startswith('/'):
        topic = kind_or_topic
        k = kind_name(kind) if kind is not None else topics.kind_for_topic(topic)
        if k is None:
            raise topics.TopicError(f'topic {topic!r} carries no known STAGE message kind: pass kind=')
        return topic, k
    k = kind_name(kind_or_topic)
    return topics.topic_for_kind(k), k


class TypedPublisher:
    """Publishes dataclasses of one kind as JSON ``std_msgs/String``."""

    def __init__(self, node, topic: str, kind: str, qos):
        self.topic, self.kind = topic, kind
        self.raw = node.create_publisher(String, topic, qos)

    def publish(self, msg: Message) -> None:
        if kind_name(msg) != self.kind:
            raise MessageError(self.kind, f'cannot publish a {kind_name(msg)} on {self.topic}')
        self.raw.publish(encode(msg))

    def get_subscription_count(self) -> int:
        return self.raw.get_subscription_count()


class TypedSubscription:
    """Decodes + validates each String; calls ``callback(msg)`` only for valid ones."""

    def __init__(self, node, topic: str, kind: str, callback: Callable[[Message], None], qos,
                 topo=None, on_reject: Optional[Callable[[MessageError], None]] = None, mission: str = ''):
        self.topic, self.kind, self.topo, self.mission = topic, kind, topo, mission
        self._node, self._callback, self._on_reject = node, callback, on_reject
        self.received = 0        # valid messages handed to the callback
        self.rejected = 0        # dropped payloads
        self.last_error: Optional[str] = None
        self.raw = node.create_subscription(String, topic, self._on_string, qos)

    def _on_string(self, string_msg: String) -> None:
        try:
            msg = decode(string_msg, self.kind)
            if not same_mission(msg, self.mission):     # another mission on this domain: not for us
                self._node.get_logger().warning(
                    f'ignored a message of mission {msg.mission!r} on {self.topic} (this is mission '
                    f'{self.mission!r}): another mission shares this ROS domain', throttle_duration_sec=WARN_THROTTLE_SEC)
                return
            if self.topo is not None:               # after the mission: another mission may run another map
                check_against_map(msg, self.topo)
        except MessageError as e:
            self.rejected += 1
            self.last_error = str(e)
            self._node.get_logger().warning(
                f'dropped message on {self.topic} ({self.rejected} so far): {e}',
                throttle_duration_sec=WARN_THROTTLE_SEC)
            if self._on_reject is not None:
                self._on_reject(e)
            return
        self.received += 1
        self._callback(msg)


def make_publisher(node, kind_or_topic: KindOrTopic, kind: Optional[KindOrTopic] = None,
                   qos=None) -> TypedPublisher:
    topic, k = resolve(kind_or_topic, kind)
    return TypedPublisher(node, topic, k, qos if qos is not None else shared_state_qos())


def make_subscription(node, kind_or_topic: KindOrTopic, callback: Callable[[Message], None],
                      kind: Optional[KindOrTopic] = None, qos=None, topo=None,
                      on_reject: Optional[Callable[[MessageError], None]] = None,
                      mission: str = '') -> TypedSubscription:
    """``topo`` (a TopoMap) adds :func:`check_against_map`; ``on_reject(err)`` is called per drop;
    with a ``mission`` id, messages of another (non-empty) mission are dropped with a throttled warning."""
    topic, k = resolve(kind_or_topic, kind)
    return TypedSubscription(node, topic, k, callback, qos if qos is not None else shared_state_qos(),
                             topo=topo, on_reject=on_reject, mission=mission)


def diagnostic_array(reports: Iterable[Health], prefix: str, hardware_id: str, stamp) -> DiagnosticArray:
    """One ``DiagnosticArray``: a ``DiagnosticStatus`` per report, named ``<prefix>: <report name>``."""
    out = DiagnosticArray()
    out.header.stamp = stamp
    for r in reports:
        out.status.append(DiagnosticStatus(level=bytes([r.level]), name=f'{prefix}: {r.name}', message=r.message,
                                           hardware_id=hardware_id,
                                           values=[KeyValue(key=k, value=v) for k, v in r.values]))
    return out


class DiagnosticsPublisher:
    """A node's ``/diagnostics`` publisher; statuses are named after the node (``robot1/stage_planner``)
    and stamped with its clock."""

    def __init__(self, node, hardware_id: str):
        self._node, self.hardware_id = node, hardware_id
        self.prefix = node.get_fully_qualified_name().lstrip('/')
        self.raw = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, diagnostics_qos())

    def publish(self, reports: Iterable[Health]) -> None:
        self.raw.publish(diagnostic_array(reports, self.prefix, self.hardware_id,
                                          self._node.get_clock().now().to_msg()))


@contextlib.contextmanager
def cli_node(name: str, ros_args):
    """A command-line tool's ROS session: rclpy initialised with ``ros_args`` (``[prog, '--ros-args',
    ...]``), a node ``name`` and a SingleThreadedExecutor holding it, yielded as ``(node, executor)``;
    the node is destroyed and rclpy shut down afterwards, however the block ends."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    rclpy.init(args=list(ros_args))
    node = None
    try:
        node = rclpy.create_node(name)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        yield node, executor
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


@contextlib.contextmanager
def sigint_ignored():
    """SIGINT ignored inside the block, the handler before it restored afterwards. A node's last
    words and its destruction run here: a stop has begun, and a second SIGINT (a supervisor's
    stop meeting the node's own exit, say after a refused start) would cut them with a
    KeyboardInterrupt traceback. SIGTERM and SIGKILL still end the process."""
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


_interrupted = []      # SIGINTs seen since interrupt_on_sigint() was installed


def interrupt_on_sigint() -> None:
    """SIGINT raises KeyboardInterrupt (the rclpy context stays valid for a node's last words) and is
    remembered: landing inside rclpy's C++ code, e.g. while a taken message is converted to Python,
    the interrupt comes out as another exception (pybind11 turns it into ``RuntimeError: Unable to
    convert call argument``), which :func:`stopped_meanwhile` still recognises as the stop."""
    _interrupted.clear()

    def handler(signum, frame):
        _interrupted.append(signum)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)


def stopped_meanwhile() -> bool:
    """True once rclpy's context is shut down, as its SIGTERM handler does, or once SIGINT arrived
    under :func:`interrupt_on_sigint`. A node's ``main`` asks this when something raised: stopped
    while the node was still being built, or interrupted inside an rclpy call, the exception is the
    stop, not a fault to report with a traceback."""
    import rclpy
    return bool(_interrupted) or not rclpy.ok()
