"""What every STAGE node's and command's ``main()`` shares: the one-line start-up failure, a parser whose
usage errors are one line, the split of a command line at ``--ros-args`` (no rclpy here).

Each node module has its own plain ``main(args=None)``, the ros2/demos way (``topo_map.map_server_node.main``
is the shortest): ``rclpy.init`` (a malformed command line: :func:`fail` with :func:`bad_ros_args`),
construct the node (its start-up validation raises a one-line error: :func:`fail`), spin, catch
``KeyboardInterrupt`` / ``ExternalShutdownException``, then ``destroy_node`` and ``rclpy.try_shutdown``.

A node that fails its start-up validation (or gets malformed ROS arguments) prints ONE stderr line
``prog: message`` and exits :data:`EXIT_BAD_START` -- never a traceback. The composed bringup
(``stage_planner.bringup.composed_bringup``) hosts the same node classes in one process and reports
a node that cannot start with the same line.
"""
from __future__ import annotations

import argparse
import sys

EXIT_BAD_START = 2


def one_line(e: BaseException) -> str:
    """The first line of an exception's message (its type name when it has none)."""
    text = str(e)
    return text.splitlines()[0] if text else type(e).__name__


def bad_ros_args(e: BaseException) -> str:
    """The message for an ``rclpy.init`` that rejected the command line."""
    return f'bad ROS arguments: {one_line(e)}'


def fail(prog: str, msg: str, code: int = EXIT_BAD_START) -> int:
    """Print ``prog: msg`` as one stderr line; returns ``code`` (default :data:`EXIT_BAD_START`)."""
    print(f'{prog}: {msg}', file=sys.stderr, flush=True)
    return code


def split_ros_args(argv):
    """``(own arguments, ['--ros-args', ...])``: a command's own flags and the tail rclpy parses."""
    argv = list(argv)
    if '--ros-args' in argv:
        k = argv.index('--ros-args')
        return argv[:k], argv[k:]
    return argv, []


class MissionConflict(RuntimeError):
    """Another mission is live on this node's ROS domain (raised out of the spin while the node
    starts); ``prog`` is the node's program name, ``label`` names the node (``robot1/stage_planner``).
    The node stops with ONE line ``prog: text``, exit 2 (a restart would meet the same mission)."""

    def __init__(self, prog: str, label: str, text: str):
        super().__init__(text)
        self.prog, self.label = prog, label


class OneLineParser(argparse.ArgumentParser):
    """argparse with ONE stderr line and exit code 2 on a usage error (no usage dump)."""

    def error(self, message):
        sys.stderr.write(f'{self.prog}: error: {message}\n')
        sys.exit(EXIT_BAD_START)


def _stop_quietly(signum, frame):
    raise SystemExit(128 + signum)


def run_node_module(argv) -> int:
    """``python -m stage_msgs_py.node_runner MODULE [ARGS...]`` = ``python -m MODULE [ARGS...]`` for a
    node module with a ``main()``, except that a SIGINT / SIGTERM that comes while MODULE is still
    importing (rclpy, torch: seconds) ends the process quietly with 128 + the signal number, not
    with a KeyboardInterrupt traceback. The supervisor starts its nodes this way because it may stop
    a node at any moment, start-up included; once ``main()`` runs, the node's own handling applies."""
    import importlib
    import signal
    if not argv:
        return fail('node_runner', 'usage: python -m stage_msgs_py.node_runner MODULE [ARGS...]')
    module, rest = argv[0], list(argv[1:])
    quiet = (signal.SIGINT, signal.SIGTERM)
    before = {s: signal.signal(s, _stop_quietly) for s in quiet}
    try:
        mod = importlib.import_module(module)
    finally:
        for s, h in before.items():
            signal.signal(s, h)
    if not callable(getattr(mod, 'main', None)):
        return fail('node_runner', f'module {module} has no main()')
    sys.argv = [getattr(mod, '__file__', None) or module] + rest
    return mod.main()


if __name__ == '__main__':
    sys.exit(run_node_module(sys.argv[1:]))
