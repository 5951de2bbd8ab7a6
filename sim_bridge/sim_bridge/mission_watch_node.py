"""``python -m sim_bridge.mission_watch_node``: wait for the end of a STAGE mission over DDS.

Subscribes ``/stage/mission_status`` (transient local, validated); on the first status that is not
``running`` prints ``mission <state> at step <n>`` (and the capture time) on stdout and exits 0.
``stage-bringup`` runs it as a child to know when the mission is over (bringup itself stays free
of rclpy).
"""
from __future__ import annotations

import sys
from typing import List, Optional

from stage_msgs_py.node_runner import NodeMain, run_node
from rclpy.node import Node

from stage_msgs_py.ros import make_subscription


class MissionWatch(Node):
    def __init__(self, **node_kwargs):
        super().__init__('mission_watch', **node_kwargs)
        self.final = None
        self.sub = make_subscription(self, 'mission_status', self._on_status)

    def _on_status(self, msg) -> None:
        if msg.state != 'running' and self.final is None:
            self.final = msg
            extra = f', capture time {msg.capture_time}' if msg.capture_time is not None else ''
            print(f'mission {msg.state} at step {msg.step}{extra}', flush=True)


NODE_MAIN = NodeMain('mission-watch', MissionWatch, until=lambda n: n.final is not None,
                     exit_code=lambda n: 0 if n.final is not None else 1)


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(NODE_MAIN, argv)


if __name__ == '__main__':
    sys.exit(main())
