"""``python -m sim_bridge.mission_watch_node``: wait for the end of a STAGE mission over DDS.

Subscribes ``/stage/mission_status`` (transient local, validated; with ``-p mission_id:=ID`` only that
mission's statuses count); on the first status that is not
``running`` prints ``mission <state> at step <n>`` (and the capture time) on stdout and exits 0
(1 if stopped before). ``stage-bringup`` runs it as a child to know when the mission is over (the
process bringup itself stays free of rclpy); the in-process bringup hosts :class:`MissionWatch`
and polls :attr:`MissionWatch.final`.
"""
from __future__ import annotations

import sys
from typing import List, Optional

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future

from stage_msgs_py.node_runner import bad_ros_args, fail
from stage_msgs_py.ros import make_subscription, stopped_meanwhile


class MissionWatch(Node):
    """``final``: the first MissionStatus that is not 'running' (None before); ``done`` completes with it."""

    PROG = 'mission-watch'
    START_ERRORS = ()     # nothing to validate

    def __init__(self, **node_kwargs):
        super().__init__('mission_watch', **node_kwargs)
        self.final = None
        self.done = Future()
        # a status of another mission on this domain must not end ours ('' = every mission)
        mission = self.declare_parameter('mission_id', '').value
        self.sub = make_subscription(self, 'mission_status', self._on_status, mission=mission)

    def _on_status(self, msg) -> None:
        if msg.state != 'running' and self.final is None:
            self.final = msg
            extra = f', capture time {msg.capture_time}' if msg.capture_time is not None else ''
            print(f'mission {msg.state} at step {msg.step}{extra}', flush=True)
            self.done.set_result(msg)


def main(args: Optional[List[str]] = None) -> int:
    """Exit 0 once the mission has ended, 1 if stopped (SIGINT / SIGTERM) before."""
    try:
        rclpy.init(args=args)
    except Exception as e:  # noqa: BLE001 -- e.g. a malformed --ros-args
        return fail(MissionWatch.PROG, bad_ros_args(e))
    node = None
    try:
        node = MissionWatch()
        rclpy.spin_until_future_complete(node, node.done)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if not stopped_meanwhile():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0 if node is not None and node.final is not None else 1


if __name__ == '__main__':
    sys.exit(main())
