"""One ``main()`` body for every STAGE node: init, build, spin, clean up, exit code.

The rclpy habits every node needs live here once: a malformed ``--ros-args`` or a start-up error
is ONE stderr line ``prog: message`` and exit 2 (never a traceback); SIGINT / SIGTERM inside spin
raise ``ExternalShutdownException`` (caught with KeyboardInterrupt); a SingleThreadedExecutor
(MultiThreadedExecutor stalls here); ``executor.shutdown()``, ``destroy_node()`` and
``rclpy.try_shutdown()`` always run.
"""
from __future__ import annotations

import signal
import sys
from typing import Callable, List, Optional, Sequence, Tuple, Type

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor


def fail(prog: str, msg: str) -> int:
    print(f'{prog}: {msg}', file=sys.stderr, flush=True)
    return 2


def run_node(prog: str, build: Callable[[], object], *, errors: Tuple[Type[BaseException], ...] = (),
             argv: Optional[Sequence[str]] = None, extra_args: Sequence[str] = (),
             graceful_sigint: bool = False, until: Optional[Callable[[object], bool]] = None,
             before_destroy: Optional[Callable[[object, SingleThreadedExecutor], None]] = None,
             exit_code: Optional[Callable[[object], int]] = None) -> int:
    """Run one node; returns the process exit code.

    build: creates and starts the node (may raise one of ``errors``: exit 2 with its message).
    extra_args: inserted after argv[0] (e.g. a default ``--ros-args --params-file``; later user
        arguments still win). graceful_sigint: SIGINT only ends the spin loop, so ``before_destroy``
        can still publish on a valid context. until(node): stop spinning when it returns True.
    before_destroy(node, executor): last words (e.g. a final state message), context still valid.
    exit_code(node): the code after a normal end (default 0).
    """
    args: List[str] = list(sys.argv if argv is None else argv)
    try:
        rclpy.init(args=args[:1] + list(extra_args) + args[1:])
    except Exception as e:  # noqa: BLE001 -- e.g. a malformed --ros-args or params file
        return fail(prog, f'bad ROS arguments: {str(e).splitlines()[0] if str(e) else type(e).__name__}')
    stop: List[bool] = []
    if graceful_sigint:
        signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    node = executor = None
    code = 0
    try:
        node = build()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stop and not (until is not None and until(node)):
            executor.spin_once(timeout_sec=0.1)
        if exit_code is not None:
            code = exit_code(node)
    except errors as e:
        code = fail(prog, str(e))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if before_destroy is not None and executor is not None:
                before_destroy(node, executor)
            if executor is not None:
                executor.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
