"""stage_msgs_py.ros over real DDS: shared QoS (transient local) and the reject path, whose warnings
stay bounded under a flood of different bad payloads (also in the sim's own subscription)."""
import json
import time

import pytest

rclpy = pytest.importorskip('rclpy')

from std_msgs.msg import String  # noqa: E402

from stage_msgs_py import topics  # noqa: E402
from stage_msgs_py.codec import EdgeStatus, RobotState  # noqa: E402
from stage_msgs_py.qos import shared_state_qos  # noqa: E402
from stage_msgs_py.ros import (WARN_THROTTLE_SEC, decode, encode, make_publisher,  # noqa: E402
                               make_subscription, resolve)
from topo_map.loader import load_map  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture
def ctx(ros_env):
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    context.try_shutdown()


def throttled_bound(elapsed, period):
    """Most warnings a throttle of ``period`` wall seconds may print in ``elapsed`` seconds (one at the
    start, one per period after it, one for rounding): a slow host floods for longer, not louder."""
    return 2 + int(elapsed / period)


def spin_until(ctx, nodes, cond, timeout=10.0):
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    deadline = time.monotonic() + timeout
    try:
        while not cond() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()
    return cond()


def test_encode_decode_roundtrip_no_dds():
    m = EdgeStatus((16, 3), 'blocked', 'robot1', 2.0)
    s = encode(m)
    assert isinstance(s, String)
    assert decode(s, 'edge_status') == m
    assert resolve('edge_status') == (topics.EDGE_STATUS, 'edge_status')
    assert resolve(RobotState) == (topics.ROBOT_STATE, 'robot_state')
    assert resolve('/robot1/edge_probe') == ('/robot1/edge_probe', 'edge_status')
    with pytest.raises(ValueError):
        resolve('/robot1/odom')


def test_late_joiner_receives_earlier_edge_status(ctx):
    pub_node = rclpy.create_node('pub_side', context=ctx)
    pub = make_publisher(pub_node, 'edge_status')
    sent = [EdgeStatus((3, 16), 'blocked', 'robot1', 1.0),
            EdgeStatus((1, 3), 'blocked', 'robot2', 2.0, source='watchdog')]
    for m in sent:
        pub.publish(m)
    # publish with nobody listening, then start the subscriber afterwards (late joiner)
    spin_until(ctx, [pub_node], lambda: False, timeout=0.3)
    sub_node = rclpy.create_node('late_sub', context=ctx)
    got = []
    sub = make_subscription(sub_node, 'edge_status', got.append, topo=load_map('simple_case'))
    assert spin_until(ctx, [pub_node, sub_node], lambda: len(got) >= 2)
    assert got == sent
    assert sub.rejected == 0 and sub.received == 2
    with pytest.raises(ValueError):
        pub.publish(RobotState('robot1', 1, 1, 0, 'idle', True, 0.0))   # wrong kind for this topic
    pub_node.destroy_node()
    sub_node.destroy_node()


def test_malformed_string_is_dropped_with_warning(ctx, capfd):
    sub_node = rclpy.create_node('strict_sub', context=ctx)
    got, rejects = [], []
    sub = make_subscription(sub_node, topics.EDGE_STATUS, got.append,
                            topo=load_map('simple_case'), on_reject=rejects.append)
    raw_node = rclpy.create_node('raw_pub', context=ctx)
    raw = raw_node.create_publisher(String, topics.EDGE_STATUS, shared_state_qos())
    for text in ['not json', '{"v": 1, "edge": [1, 2], "status": "blocked", "reporter": "x", "stamp": 0}']:
        raw.publish(String(data=text))
    assert spin_until(ctx, [sub_node, raw_node], lambda: len(rejects) >= 2)
    assert got == []
    assert sub.rejected == 2 and sub.received == 0
    assert 'not an edge' in sub.last_error and '\n' not in sub.last_error
    err = capfd.readouterr().err
    assert err.count('dropped message on /stage/edge_status') == 1    # throttled: one warning for two drops
    raw_node.destroy_node()
    sub_node.destroy_node()


def garbage(i: int) -> str:
    return [f'garbage {i}', json.dumps({'v': 1, f'x{i}': i}),
            json.dumps({'v': 1, 'kind': 'robot_state', 'robot': f'robot{i + 10}', 'node': 1, 'goal': 1, 'step': 0,
                        'mode': 'idle', 'alive': True, 'stamp': 1.0})][i % 3]


@pytest.mark.slow
def test_flood_of_different_bad_payloads_gives_bounded_warnings(ctx, capfd):
    """3,000 different bad payloads (handed to the callback: no DDS needed) in the map server's kind
    of subscription: rclpy throttles the warning by its call site, not by the payload."""
    node = rclpy.create_node('flood_listener', context=ctx)
    got = []
    sub = make_subscription(node, 'robot_state', got.append, topo=load_map('simple_case'))
    start = time.monotonic()
    for i in range(3000):
        sub._on_string(String(data=garbage(i)))
    elapsed = time.monotonic() - start
    node.destroy_node()
    lines = [ln for ln in capfd.readouterr().err.splitlines() if 'dropped message' in ln]
    assert sub.rejected == 3000 and not got
    assert 1 <= len(lines) <= throttled_bound(elapsed, WARN_THROTTLE_SEC), (elapsed, lines)


@pytest.mark.slow
def test_sim_robot_state_flood_gives_bounded_warnings(ctx, capfd):
    from sim_bridge.sim_node import SimNode
    node = SimNode(context=ctx)
    start = time.monotonic()
    try:
        for i in range(3000):
            node._on_state(String(data=garbage(i)))
    finally:
        elapsed = time.monotonic() - start
        node.close()
        node.destroy_node()
    lines = [ln for ln in capfd.readouterr().err.splitlines() if 'ignored robot_state' in ln]
    assert 1 <= len(lines) <= throttled_bound(elapsed, SimNode.STATE_WARN_PERIOD_S), (elapsed, lines)


def test_sigint_inside_an_rclpy_call_counts_as_the_stop_whatever_it_turns_into():
    """A SIGINT landing in rclpy's C++ code can leave it as another exception (pybind11's
    'Unable to convert call argument' RuntimeError while a taken message is converted): with
    interrupt_on_sigint installed, stopped_meanwhile() says it was the stop, so a node's main exits
    cleanly instead of re-raising; without a SIGINT it says no (a real fault is still raised)."""
    import os
    import signal
    import rclpy
    from stage_msgs_py.ros import interrupt_on_sigint, stopped_meanwhile
    before = signal.getsignal(signal.SIGINT)
    rclpy.init()
    try:
        interrupt_on_sigint()
        assert not stopped_meanwhile()
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)             # the handler runs at the next bytecode
        assert stopped_meanwhile() and rclpy.ok()    # the context is still valid for the last words
        interrupt_on_sigint()           # a fresh install (the next main) starts clean
        assert not stopped_meanwhile()
    finally:
        signal.signal(signal.SIGINT, before)
        rclpy.try_shutdown()
    assert stopped_meanwhile()          # the context's shutdown is a stop too
