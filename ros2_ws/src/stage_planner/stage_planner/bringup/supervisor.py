"""The process bringup (``stage-bringup``, :mod:`stage_planner.bringup.cli`): start a simulated
STAGE team (map server, one planner per robot, sim bridge) as subprocesses on one ROS domain, stream
their logs with a ``[node]`` prefix, wait for the end of the mission, then stop every child (SIGINT,
then SIGTERM, then SIGKILL; SIGTERM at once for a child still starting).

    stage-bringup --map simple_case --policy policies/simple_case/p05.pt \\
        --scenario sim_bridge/config/simple_blocked.yaml --time-scale 20 --out /tmp/run

The node list is :func:`stage_planner.bringup.nodes_spec.node_list` (the launch files use the same one).
The end of the mission is the first MissionStatus that is not 'running', received over DDS by a
helper child (:data:`stage_planner.bringup.mission.WATCH`, ``sim_bridge.mission_watch_node``; this
process stays free of rclpy). Result: ``captured`` (exit 0), else a mission timeout, ``--timeout``
or a child that died (exit 1).

The sim is started once every planner has logged its start-up line (or exited, or
:data:`READY_WAIT_S` passed): its clock, which every other node runs on, must not run while a
planner is still loading its policy, or the team's teammate timeouts would count that planner gone.
With ``manage_lifecycle`` (``--lifecycle``) the planners start unconfigured and, before the sim,
this process configures and activates each through its lifecycle services (:func:`lifecycle_up`),
as Nav2's lifecycle manager does; a restarted planner is brought up the same way, and a planner that
does not end active ends the mission (``lifecycle_failed``).

Each child's command line is printed on stderr as it starts (``stage-bringup: start LABEL (pid P): CMD``).
A planner or the map server that dies before the mission ends (a non-zero exit or a signal) is
started again, up to ``restarts`` times each, with the same command line: a planner resumes from its
state file, the map server reads its map again and hears the team's state again on the
transient-local topics, and the mission goes on. One that exits 0 (it was asked to stop) or 2 (it
refused its parameters, and would refuse them again) ends the mission, as the sim or a node out of
restarts do.

The in-process alternative (``--in-process``) is :mod:`stage_planner.bringup.composed_bringup`;
both start from :func:`stage_planner.bringup.mission.prepare`.
"""
from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from typing import Dict, List

from stage_msgs_py.node_runner import EXIT_BAD_START

from stage_planner.bringup.mission import (DEFAULT_RESTARTS, PROG, WATCH, Result, finish_result, new_result, prepare,
                                          watch_args)
from stage_planner.bringup.nodes_spec import (MAP_SERVER_MODULE, NODE_RUNNER, PLANNER_MODULE, SIM_MODULE,
                                              BringupConfig, NodeSpec,
                                              command)

# the line the mission watch prints at the end of the mission
_END = re.compile(r'mission (captured|timeout|aborted) at step (\d+)')
# the line a planner logs when it has loaded its map and policy and subscribed (planner_node._start)
_PLANNER_READY = re.compile(r'planner for \S+ on map ')
READY_WAIT_S = 120.0     # wall seconds the sim waits for the planners to come up
LIFECYCLE_MODULE = 'stage_planner.ros.lifecycle_cli'
LIFECYCLE_WAIT_S = 60.0  # wall seconds a managed planner has to offer its lifecycle services and answer


def _default_sigint() -> None:
    # A shell without job control starts background jobs with SIGINT ignored, and Python keeps an
    # inherited SIG_IGN (no KeyboardInterrupt): give every child the default so SIGINT stops it.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Child:
    def __init__(self, spec: NodeSpec, cmd: List[str], log_path: str, sink, append: bool = False):
        self.spec, self.cmd, self.log_path = spec, cmd, log_path
        # a restarted child goes on in the log of the one it replaces
        self.log = open(log_path, 'a' if append else 'w', encoding='utf-8')
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     bufsize=1, start_new_session=True, preexec_fn=_default_sigint)
        self.spoke = threading.Event()     # its first line came: its node (and rclpy's signal handling) is up
        self.thread = threading.Thread(target=self._pump, args=(sink,), daemon=True)
        self.thread.start()

    def _pump(self, sink) -> None:
        for line in self.proc.stdout:
            self.spoke.set()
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
    """SIGINT every child, then SIGTERM, then SIGKILL, waiting ``grace`` seconds between. A child that
    has not printed its first line yet is still importing: SIGINT there is a KeyboardInterrupt
    traceback in the mission's log, and it has nothing to close, so it gets SIGTERM at once."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [c for c in children if c.proc.poll() is None]
        if not alive:
            break
        for c in alive:
            c.signal(signal.SIGTERM if sig == signal.SIGINT and not c.spoke.is_set() else sig)
        end = time.monotonic() + grace
        while time.monotonic() < end and any(c.proc.poll() is None for c in alive):
            time.sleep(0.05)
    for c in children:
        c.thread.join(timeout=2.0)
        c.log.close()


def exit_text(code: int) -> str:
    """``code 3`` or ``signal SIGKILL`` (Popen's negative return code)."""
    if code < 0:
        try:
            return f'signal {signal.Signals(-code).name}'
        except ValueError:
            return f'signal {-code}'
    return f'code {code}'


def wait_for_planners(children: List[Child], ready: set, limit: float = READY_WAIT_S) -> None:
    """Until every planner child has logged its start-up line or exited, at most ``limit`` s."""
    end = time.monotonic() + limit
    planners = [c for c in children if c.spec.module == PLANNER_MODULE]
    while time.monotonic() < end and any(c.spec.label not in ready and c.proc.poll() is None for c in planners):
        time.sleep(0.05)


def lifecycle_up(specs: List[NodeSpec], wait_s: float = LIFECYCLE_WAIT_S) -> Dict[str, str]:
    """Configure and activate planners started with ``autostart: false`` through their lifecycle
    services (``stage-lifecycle NODE configure activate``, one process per planner, run together);
    returns label -> the tool's one line for each planner that did not end active."""
    procs = [(s, subprocess.Popen([sys.executable, '-m', LIFECYCLE_MODULE, f'{s.namespace}/{s.name}', 'configure',
                                   'activate', '--timeout', str(wait_s)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)) for s in specs]
    failed = {}
    for s, p in procs:
        try:
            _, err = p.communicate(timeout=3 * wait_s)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
        if p.returncode != 0:
            failed[s.label] = (err.strip().splitlines() or [f'{LIFECYCLE_MODULE} exited with {exit_text(p.returncode)}'])[-1]
    return failed


def restartable(spec: NodeSpec, code: int) -> bool:
    """Whether a child that exited with ``code`` before the end of the mission is started again:
    planners (their state file lets them resume) and the map server (it keeps no state the
    transient-local topics do not give back), not the sim (its episode would start over); and not a
    deliberate stop (0) or a refusal of their parameters (2), which the same command line would meet again."""
    return spec.module in (PLANNER_MODULE, MAP_SERVER_MODULE) and code not in (0, EXIT_BAD_START)


def run(cfg: BringupConfig, timeout: float, quiet: bool = False, linger_s: float = 1.0,
        restarts: int = DEFAULT_RESTARTS) -> Result:
    """Start the nodes as children, wait for the mission's end or ``timeout`` wall seconds, restarting
    a dead planner up to ``restarts`` times; returns the result
    (:func:`stage_planner.bringup.mission.new_result`) with every child's ``exit_codes`` (of its last
    process) and ``restarts`` (label -> restarts made)."""
    specs = prepare(cfg)
    result = new_result()
    done = threading.Event()
    ready = set()            # planners that logged their start-up line
    lock = threading.Lock()
    restarted: Dict[str, int] = {}

    def note(msg: str) -> None:
        with lock:
            print(f'{PROG}: {msg}', file=sys.stderr, flush=True)

    def start(spec: NodeSpec, cmd: List[str], log: str, append: bool = False) -> Child:
        c = Child(spec, cmd, log, sink, append)
        note(f'start {spec.label} (pid {c.proc.pid}): {shlex.join(cmd)}')
        return c

    def sink(child: Child, line: str) -> None:
        if not quiet:
            with lock:
                print(f'[{child.spec.label}] {line}', flush=True)
        if child.spec.module == PLANNER_MODULE and _PLANNER_READY.search(line):
            ready.add(child.spec.label)
        m = _END.search(line)
        if m and child.spec.module == WATCH.module:
            result.update(state=m.group(1), step=int(m.group(2)))
            done.set()

    def manage(planners: List[NodeSpec]) -> bool:
        """With ``manage_lifecycle``: bring ``planners`` up; False (and the result set) if one did not."""
        if not cfg.manage_lifecycle or not planners:
            return True
        note(f'lifecycle: configure + activate {", ".join(p.label for p in planners)}')
        for label, line in lifecycle_up(planners).items():
            note(f'lifecycle: {label}: {line}')
            result.update(state='lifecycle_failed', failed=label)
        return result['state'] == 'running'

    children: List[Child] = []
    try:
        for s, pfile in specs:
            if s.module == SIM_MODULE:
                if not manage([c.spec for c in children if c.spec.module == PLANNER_MODULE]):
                    break
                wait_for_planners(children, ready)
            log = os.path.join(cfg.out_dir, 'logs', f'{s.label.replace("/", "_")}.log')
            os.makedirs(os.path.dirname(log), exist_ok=True)
            children.append(start(s, command(s, pfile, sys.executable), log))
        else:
            # the mission's end comes from /stage/mission_status, watched by a helper node
            # through the node runner too: a mission stopped while it imports ends it without a traceback
            children.append(start(WATCH, [sys.executable, '-m', NODE_RUNNER, WATCH.module] + watch_args(cfg),
                                  os.path.join(cfg.out_dir, 'logs', 'mission_watch.log')))
        end = time.monotonic() + (timeout if result['state'] == 'running' else 0.0)   # a failed start ends here
        while not done.is_set() and time.monotonic() < end:
            dead = [c for c in children if c.proc.poll() is not None and c.spec is not WATCH]
            for c in dead:
                if done.is_set():
                    break
                label, code = c.spec.label, c.proc.returncode
                n = restarted.get(label, 0)
                if not restartable(c.spec, code) or n >= restarts:
                    result.update(state='child_exited', failed=label, code=code)
                    if restartable(c.spec, code):
                        result['restarts_used'] = n
                    break
                c.thread.join(timeout=2.0)
                c.log.close()
                restarted[label] = n + 1
                note(f'{label} exited with {exit_text(code)} before the end of the mission: '
                     f'restart {n + 1} of {restarts}')
                children[children.index(c)] = start(c.spec, c.cmd, c.log_path, append=True)
                if not manage([c.spec]):
                    break
            if result['state'] != 'running':
                break
            done.wait(0.1)
        if not done.is_set() and result['state'] == 'running':
            result['state'] = 'wall_timeout'
        if done.is_set():
            time.sleep(linger_s)    # let the sim's recorder take in the last messages
    finally:
        stop_all(children)
    result['exit_codes'] = {c.spec.label: c.proc.returncode for c in children}
    result['restarts'] = restarted
    return finish_result(result)
