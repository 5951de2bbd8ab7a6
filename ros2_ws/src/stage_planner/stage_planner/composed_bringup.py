"""``stage-bringup --in-process`` (= ``python -m stage_planner.composed_bringup [bringup args]``):
one mission with every node in ONE process.

The nodes of :func:`stage_planner.nodes_spec.node_list` (map server, one planner per robot in
``/<robot>``, sim bridge) and the mission watch are separate rclpy ``Node`` objects in one context,
spun by one SingleThreadedExecutor (MultiThreadedExecutor stalls on a 2-core machine). They still
talk over DDS topics exactly as separate processes do (rclpy has no intra-process shortcut): same
topic names, QoS and parameters -- each node gets, as its ``cli_args``, the very ``--ros-args`` its
own process would get (name, namespace, the params file of :func:`stage_planner.bringup.prepare`,
the node's default arguments). What it saves is the Python / torch / rclpy start-up and shutdown of
five processes per mission, which dominates a short simulated mission.

Outputs as ``stage-bringup``: ``episode.jsonl``, ``bag/``, ``params/``, ``state/`` in ``--out``;
node logs go to this process's stderr (each line names its node). Exit 0 captured, 1 mission
timeout / ``--timeout`` / a node failed to start, 2 bad arguments, 130 interrupted.
"""
from __future__ import annotations

import importlib
import signal
import sys
import time
from typing import List, Optional, Tuple

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from stage_msgs_py.node_runner import NodeMain, fail

from .bringup import WATCH, prepare
from .nodes_spec import BringupConfig, ros_args


def node_main(module: str) -> NodeMain:
    """The :class:`NodeMain` a node module runs its own process with (``python -m module``)."""
    return importlib.import_module(module).NODE_MAIN


def run(cfg: BringupConfig, timeout: float, linger_s: float = 1.0) -> dict:
    """Host the mission's nodes here until the mission ends or ``timeout`` wall seconds;
    returns ``{'state', 'step', 'exit'}`` like :func:`stage_planner.bringup.run`."""
    specs = prepare(cfg) + [(WATCH, '')]
    rclpy.init(args=[])       # no global ROS arguments: each node has its own cli_args
    stop: List[bool] = []
    # SIGINT only ends the loop, so the planners' last words and the sim's log / bag close still run
    # on a valid context (as a planner process does); SIGTERM shuts the context down (rclpy's handler)
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    executor = SingleThreadedExecutor()
    hosted: List[Tuple[NodeMain, object]] = []
    result = {'state': 'running', 'step': None}
    try:
        for spec, pfile in specs:
            m = node_main(spec.module)
            try:
                node = m.build(cli_args=list(m.extra_args()) + ros_args(spec, pfile))
            except m.errors as e:
                fail(m.prog, str(e))        # the one line the node's own process would print
                result.update(state='node_failed', failed=spec.label)
                break
            hosted.append((m, node))
            executor.add_node(node)
        else:
            watch = hosted[-1][1]
            end = time.monotonic() + timeout
            while rclpy.ok() and not stop and watch.final is None and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.1)
            if watch.final is not None:
                result.update(state=watch.final.state, step=watch.final.step)
                linger = time.monotonic() + linger_s      # let the sim's recorder take in the last messages
                while rclpy.ok() and not stop and time.monotonic() < linger:
                    executor.spin_once(timeout_sec=0.05)
            else:
                result['state'] = 'wall_timeout' if rclpy.ok() and not stop else 'interrupted'
    except (KeyboardInterrupt, ExternalShutdownException):
        result['state'] = 'interrupted'
    finally:
        # start order: the planners' last words are spun (and recorded) before the sim closes its bag
        for m, node in hosted:
            if m.before_destroy is not None:
                try:
                    m.before_destroy(node, executor)
                except (Exception, KeyboardInterrupt):  # noqa: BLE001 -- one node's last words must not stop the others' clean-up
                    pass
        executor.shutdown()
        for _, node in hosted:
            node.destroy_node()
        rclpy.try_shutdown()
    result['exit'] = 0 if result['state'] == 'captured' else 1
    return result


def main(argv: Optional[List[str]] = None) -> int:
    from .bringup import main as bringup_main
    return bringup_main(['--in-process'] + list(sys.argv[1:] if argv is None else argv))


if __name__ == '__main__':
    sys.exit(main())
