"""The process bringup (``stage-bringup``, :mod:`stage_planner.bringup.cli`): start a simulated
STAGE team (map server, one planner per robot, sim bridge) as subprocesses on one ROS domain, stream
their logs with a ``[node]`` prefix, wait for the end of the mission, then stop every child (SIGINT,
then SIGTERM, then SIGKILL).

    stage-bringup --map simple_case --policy policies/simple_case/p05.pt \\
        --scenario sim_bridge/config/simple_blocked.yaml --time-scale 20 --out /tmp/run

The node list is :func:`stage_planner.bringup.nodes_spec.node_list` (the launch files use the same one).
The end of the mission is the first MissionStatus that is not 'running', received over DDS by a
helper child (:data:`stage_planner.bringup.mission.WATCH`, ``sim_bridge.mission_watch_node``; this
process stays free of rclpy). Result: ``captured`` (exit 0), else a mission timeout, ``--timeout``
or a child that died (exit 1).

The in-process alternative (``--in-process``) is :mod:`stage_planner.bringup.composed_bringup`;
both start from :func:`stage_planner.bringup.mission.prepare`.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from typing import List

from stage_planner.bringup.mission import WATCH, Result, finish_result, new_result, prepare
from stage_planner.bringup.nodes_spec import BringupConfig, NodeSpec, command

# the line the mission watch prints at the end of the mission
_END = re.compile(r'mission (captured|timeout|aborted) at step (\d+)')


def _default_sigint() -> None:
    # A shell without job control starts background jobs with SIGINT ignored, and Python keeps an
    # inherited SIG_IGN (no KeyboardInterrupt): give every child the default so SIGINT stops it.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Child:
    def __init__(self, spec: NodeSpec, cmd: List[str], log_path: str, sink):
        self.spec, self.cmd = spec, cmd
        self.log = open(log_path, 'w', encoding='utf-8')
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     bufsize=1, start_new_session=True, preexec_fn=_default_sigint)
        self.thread = threading.Thread(target=self._pump, args=(sink,), daemon=True)
        self.thread.start()

    def _pump(self, sink) -> None:
        for line in self.proc.stdout:
            self.log.write(line)
            self.log.flush()
            sink(self, line.rstrip('\n'))

    def signal(self, sig) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)   # own session: reaches only this child's group
            except ProcessLookupError:
                pass


def stop_all(children: List[Child], grace: float = 5.0) -> None:
    """SIGINT every child, then SIGTERM, then SIGKILL, waiting ``grace`` seconds between."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [c for c in children if c.proc.poll() is None]
        if not alive:
            break
        for c in alive:
            c.signal(sig)
        end = time.monotonic() + grace
        while time.monotonic() < end and any(c.proc.poll() is None for c in alive):
            time.sleep(0.05)
    for c in children:
        c.thread.join(timeout=2.0)
        c.log.close()


def run(cfg: BringupConfig, timeout: float, quiet: bool = False, linger_s: float = 1.0) -> Result:
    """Start the nodes as children, wait for the mission's end or ``timeout`` wall seconds; returns
    the result (:func:`stage_planner.bringup.mission.new_result`) with every child's ``exit_codes``."""
    specs = prepare(cfg)
    result = new_result()
    done = threading.Event()
    lock = threading.Lock()

    def sink(child: Child, line: str) -> None:
        if not quiet:
            with lock:
                print(f'[{child.spec.label}] {line}', flush=True)
        m = _END.search(line)
        if m and child.spec.module == WATCH.module:
            result.update(state=m.group(1), step=int(m.group(2)))
            done.set()

    children: List[Child] = []
    try:
        for s, pfile in specs:
            log = os.path.join(cfg.out_dir, 'logs', f'{s.label.replace("/", "_")}.log')
            os.makedirs(os.path.dirname(log), exist_ok=True)
            children.append(Child(s, command(s, pfile, sys.executable), log, sink))
        # the mission's end comes from /stage/mission_status, watched by a helper node
        children.append(Child(WATCH, [sys.executable, '-m', WATCH.module], os.path.join(cfg.out_dir, 'logs',
                                                                                      'mission_watch.log'), sink))
        end = time.monotonic() + timeout
        while not done.is_set() and time.monotonic() < end:
            dead = [c for c in children if c.proc.poll() is not None and c.spec is not WATCH]
            if dead:
                result.update(state='child_exited', failed=dead[0].spec.label, code=dead[0].proc.returncode)
                break
            done.wait(0.1)
        if not done.is_set() and result['state'] == 'running':
            result['state'] = 'wall_timeout'
        if done.is_set():
            time.sleep(linger_s)    # let the sim's recorder take in the last messages
    finally:
        stop_all(children)
    result['exit_codes'] = {c.spec.label: c.proc.returncode for c in children}
    return finish_result(result)
