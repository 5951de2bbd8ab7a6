"""``stage-bringup``: start a simulated STAGE team (map server, one planner per robot, sim bridge)
as subprocesses on one ROS domain, stream their logs with a ``[node]`` prefix, wait for the end
of the mission, then stop every child (SIGINT, then SIGTERM, then SIGKILL).

    stage-bringup --map simple_case --policy policies/simple_case/p05.pt \\
        --scenario sim_bridge/config/simple_blocked.yaml --time-scale 20 --out /tmp/run

The node list is :func:`stage_planner.nodes_spec.node_list` (the launch files use the same one).
The end of the mission is the first MissionStatus that is not 'running', received over DDS by a
helper child (``sim_bridge.mission_watch_node``; bringup itself stays free of rclpy). Exit: 0 captured, 1 mission timeout / --timeout / a child died, 2 bad arguments.

``--in-process``: the same nodes (and the mission watch) as rclpy nodes in ONE process, still
talking over DDS (:mod:`stage_planner.composed_bringup`): same outputs, no per-node start-up cost.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import List, Optional, Tuple

from .nodes_spec import BringupConfig, NodeSpec, command, node_list, params_yaml
from .planner_config import TIMINGS

_END = re.compile(r'mission (captured|timeout|aborted) at step (\d+)')
WATCH = NodeSpec('mission_watch', 'sim_bridge', '', 'sim_bridge.mission_watch_node', '', ())


class _Parser(argparse.ArgumentParser):
    def error(self, message):   # one stderr line, exit 2 (argparse would add the usage)
        print(f'{self.prog}: error: {message}', file=sys.stderr)
        sys.exit(2)


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    ap = _Parser(prog='stage-bringup', description=__doc__.split('\n\n')[0])
    ap.add_argument('--map', default='simple_case', help='shipped map name or path (default simple_case)')
    ap.add_argument('--policy', default='baseline:optimistic', help='checkpoint path or baseline:<name>')
    ap.add_argument('--scenario', default='', help='sim scenario YAML (default: drawn from the priors)')
    ap.add_argument('--seed', type=int, default=-1, help='episode seed (default: the scenario\'s)')
    ap.add_argument('--time-scale', type=float, default=1.0, help='sim seconds per wall second (default 1)')
    ap.add_argument('--speed', type=float, default=1.0, help='robot speed in m/s (default 1)')
    ap.add_argument('--num-robots', type=int, default=0, help='team size override (default: as in the map)')
    ap.add_argument('--timing', default='lockstep', choices=TIMINGS)
    ap.add_argument('--out', default='', help='output dir: episode.jsonl, bag/, logs (default: a temp dir)')
    ap.add_argument('--timeout', type=float, default=300.0, help='wall seconds before giving up (default 300)')
    ap.add_argument('--no-map-server', action='store_true', help='do not start topo_map\'s map server')
    ap.add_argument('--in-process', action='store_true',
                    help='host every node in this one process (still over DDS) instead of one process each')
    return ap.parse_args(argv)


def check_args(a: argparse.Namespace) -> Optional[str]:
    if not a.time_scale > 0:
        return f'--time-scale must be > 0, got {a.time_scale}'
    if not a.speed > 0:
        return f'--speed must be > 0, got {a.speed}'
    if not a.timeout > 0:
        return f'--timeout must be > 0, got {a.timeout}'
    if a.num_robots < 0:
        return f'--num-robots must be >= 0, got {a.num_robots}'
    if a.scenario and not os.path.isfile(a.scenario):
        return f'--scenario: no such file {a.scenario!r}'
    if not a.policy.startswith('baseline:') and not os.path.isfile(a.policy):
        return f'--policy: no such checkpoint file {a.policy!r}'
    from topo_map.loader import MapError, load_map
    try:
        load_map(a.map)
    except MapError as e:
        return f'--map: {e}'
    return None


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


def prepare(cfg: BringupConfig) -> List[Tuple[NodeSpec, str]]:
    """The output dir, no stale planner state, one params file per node: ``[(spec, params file)]``
    in start order (both the process and the in-process bringup start from this)."""
    os.makedirs(cfg.out_dir, exist_ok=True)
    out = []
    for s in node_list(cfg):
        # a new mission: planners must not resume from an earlier run's records in a reused --out
        stale = s.params.get('state_file')
        if stale and os.path.isfile(stale):
            os.remove(stale)
        pfile = os.path.join(cfg.out_dir, 'params', f'{s.label.replace("/", "_")}.yaml')
        os.makedirs(os.path.dirname(pfile), exist_ok=True)
        with open(pfile, 'w', encoding='utf-8') as f:
            f.write(params_yaml(s))
        out.append((s, pfile))
    return out


def run(cfg: BringupConfig, timeout: float, quiet: bool = False, linger_s: float = 1.0) -> dict:
    """Start the nodes, wait for the mission's end or ``timeout``; returns ``{'state', 'step', 'exit'}``."""
    specs = prepare(cfg)
    result = {'state': 'running', 'step': None}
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
    result['exit'] = 0 if result['state'] == 'captured' else 1
    return result


def main(argv: Optional[List[str]] = None) -> int:
    a = parse_args(argv)
    err = check_args(a)
    if err:
        print(f'stage-bringup: error: {err}', file=sys.stderr)
        return 2
    out = a.out or tempfile.mkdtemp(prefix='stage_bringup_')
    cfg = BringupConfig(map=a.map, policy=a.policy, scenario=os.path.abspath(a.scenario) if a.scenario else '',
                        seed=a.seed, time_scale=a.time_scale, speed=a.speed, num_robots=a.num_robots,
                        timing=a.timing, out_dir=os.path.abspath(out), with_map_server=not a.no_map_server)
    if a.in_process:
        from .composed_bringup import run as runner   # imports rclpy: only when asked for
    else:
        runner = run
    print(f'stage-bringup: {len(node_list(cfg))} nodes{" in one process" if a.in_process else ""}, '
          f'output in {cfg.out_dir}', flush=True)
    try:
        res = runner(cfg, a.timeout)
    except KeyboardInterrupt:
        res = {'state': 'interrupted', 'exit': 1}
    msg = f'stage-bringup: mission {res["state"]}'
    if res.get('step') is not None:
        msg += f' at step {res["step"]}'
    if res.get('failed') and 'code' in res:
        msg += f' ({res["failed"]} exited with code {res["code"]}; see {cfg.out_dir}/logs)'
    elif res.get('failed'):
        msg += f' ({res["failed"]} failed to start: see its line above)'
    print(msg, file=sys.stderr if res['exit'] else sys.stdout, flush=True)
    return 130 if res['state'] == 'interrupted' else res['exit']


if __name__ == '__main__':
    sys.exit(main())
