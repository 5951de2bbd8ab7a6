"""One ``main()`` body for every STAGE node: init, build, spin, clean up, exit code.

The rclpy habits every node needs live here once: a malformed ``--ros-args`` or a start-up error
is ONE stderr line ``prog: message`` and exit 2 (never a traceback); SIGINT / SIGTERM inside spin
raise ``ExternalShutdownException`` (caught with KeyboardInterrupt); a SingleThreadedExecutor
(MultiThreadedExecutor stalls here); ``executor.shutdown()``, ``destroy_node()`` and
``rclpy.try_shutdown()`` always run.

Each node module describes itself once as a :class:`NodeMain`; :func:`run_node` runs it as its own
process, and ``stage_planner.composed_bringup`` hosts several in one process from the same
descriptions (``build(cli_args=[...])`` gives each node its own name, namespace and params file).
"""
from __future__ import annotations

import signal
import sys
from dataclasses import dataclass
from typing import Callable, List, Optional, Sequence, Tuple, Type

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor


def fail(prog: str, msg: str) -> int:
    print(f'{prog}: {msg}', file=sys.stderr, flush=True)
    return 2


@dataclass(frozen=True)
class NodeMain:
    """How to run one node (see :func:`run_node` for the meaning of each field).

    build(**node_kwargs): creates and starts the node; ``node_kwargs`` go to ``rclpy.node.Node``
        (e.g. ``cli_args``); may raise one of ``errors`` (a one-line message).
    extra_args(): default ROS arguments put before the user's (e.g. a shipped ``--params-file``).
    graceful_sigint: SIGINT only ends the spin loop, so ``before_destroy`` can still publish on a
        valid context. until(node): stop spinning when it returns True.
    before_destroy(node, executor): last words (e.g. a final state message), context still valid.
    exit_code(node): the code after a normal end (default 0).
    """

    prog: str
    build: Callable[..., object]
    errors: Tuple[Type[BaseException], ...] = ()
    extra_args: Callable[[], Sequence[str]] = lambda: ()
    graceful_sigint: bool = False
    until: Optional[Callable[[object], bool]] = None
    before_destroy: Optional[Callable[[object, SingleThreadedExecutor], None]] = None
    exit_code: Optional[Callable[[object], int]] = None


def run_node(m: NodeMain, argv: Optional[Sequence[str]] = None) -> int:
    """Run one node as this process; returns the process exit code."""
    args: List[str] = list(sys.argv if argv is None else argv)
    try:
        rclpy.init(args=args[:1] + list(m.extra_args()) + args[1:])
    except Exception as e:  # noqa: BLE001 -- e.g. a malformed --ros-args or params file
        return fail(m.prog, f'bad ROS arguments: {str(e).splitlines()[0] if str(e) else type(e).__name__}')
    stop: List[bool] = []
    if m.graceful_sigint:
        signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    node = executor = None
    code = 0
    try:
        node = m.build()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stop and not (m.until is not None and m.until(node)):
            executor.spin_once(timeout_sec=0.1)
        if m.exit_code is not None:
            code = m.exit_code(node)
    except m.errors as e:
        code = fail(m.prog, str(e))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if m.before_destroy is not None and executor is not None:
                m.before_destroy(node, executor)
            if executor is not None:
                executor.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
