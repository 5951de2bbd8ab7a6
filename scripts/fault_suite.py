#!/usr/bin/env python3
"""Fault-injection suite: STAGE missions through the full ROS 2 stack (``stage-bringup``, one process
per node) with one injected fault each, and what became of them.

    python scripts/fault_suite.py --missions 50 --out results/reliability      # resumable
    python scripts/fault_suite.py --map MY_MAP.yaml --policy MY_ACTOR.pt --missions 16 \
        --out results/reliability_mine --report results/reliability_mine.md   # any map and policy

By default each mission runs simple_case with 2 robots (policy ``policies/simple_case/p05.pt``,
scenario ``sim_bridge/config/simple_{blocked,passable}.yaml``); with ``--map`` another map, whose edge
statuses and target start each mission draws from the map's priors with the mission's index as the
episode seed. Time scale 2, a ROS domain per mission; each gets the fault of its index (``FAULTS`` in
turn). "The first / last robot" are the first / last of the map's scenario:

* ``none`` -- control.
* ``planner_kill`` -- the last robot's planner SIGKILLed after team step 2; bringup restarts it (it
  resumes from its state file).
* ``odom_jump`` -- five odometry messages on the first robot's ``odom`` that put it 8 m beyond the
  map's far corner.
* ``odom_dropout`` -- the sim stopped (SIGSTOP) for 3 wall seconds, then continued: no odometry, no clock.
* ``forged`` -- on the shared topics (about the map's first vulnerable edge, or its first edge): an edge
  report by a robot not in the map, a 20 kB payload, a RobotState of the last robot at step 50,
  garbage JSON, a TargetFound by a robot not in the map.
* ``other_mission`` -- a second ``stage-bringup`` started on the same domain (the first mission's sim held meanwhile).
* ``sim_sigint`` / ``sim_kill`` -- the sim stopped by SIGINT / SIGKILL after team step 2 (unrecoverable).
* ``planner_stall`` -- the last robot's planner stopped (SIGSTOP) for 3 wall seconds, then continued:
  a hung process, not a dead one (its teammates hear nothing meanwhile).
* ``map_server_kill`` -- topo_map's map server SIGKILLed after team step 2; bringup restarts it (it
  keeps no state the transient-local topics do not give back), and the planners and the sim, which
  hold the map already, go on.

Recorded per mission: bringup's exit code and last line; whether the node sequence of
``episode.jsonl`` equals the pure environment's; whether the bag reads back (``read_bag`` repairs a
bag whose writer was killed); whether every ``episode.jsonl`` line is whole and (unless the sim was
SIGKILLed) the end record is there; edge reports a planner made after the sim died (must be none).
A recoverable fault passes when the mission is captured and equals the pure environment; an
unrecoverable one when bringup exits 1 with no false edge report. Results: ``OUT/runs/*.json`` (one
per mission, with the commit it ran on: a rerun skips the missions already recorded; delete a
record to run that mission again; records of another map or policy are refused), the report
``--report`` (``results/reliability.md``) and ``.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FAULTS = ('none', 'planner_kill', 'odom_jump', 'odom_dropout', 'forged', 'other_mission', 'sim_sigint', 'sim_kill',
          'planner_stall', 'map_server_kill')
RECOVERABLE = {'none', 'planner_kill', 'odom_jump', 'odom_dropout', 'forged', 'other_mission', 'planner_stall',
               'map_server_kill'}
DEFAULT_MAP = 'simple_case'
POLICY = os.path.join(REPO, 'policies', 'simple_case', 'p05.pt')
SCENARIOS = [os.path.join(REPO, 'sim_bridge', 'config', f'simple_{s}.yaml') for s in ('blocked', 'passable')]
TIME_SCALE = 2.0
PID_RE = re.compile(r'stage-bringup: start (\S+) \(pid (\d+)\)')


def _abs(spec: str) -> str:
    """A map / policy argument as the mission commands take it: a file as an absolute path, else as given
    (a shipped map name, a shipped policy name, ``baseline:<name>``)."""
    return os.path.abspath(spec) if os.path.isfile(spec) else spec


def _rel(spec: str) -> str:
    """A map / policy argument as records and reports name it: a file inside the checkout relative to it."""
    a = _abs(spec)
    return os.path.relpath(a, REPO) if os.path.isabs(a) and a.startswith(REPO + os.sep) else spec


class Setup:
    """What every mission of a suite shares: the map (path or shipped name), its topology, the policy,
    and the missions' scenarios (simple_case: the two scenario files in turn; another map: none, the
    episode seed is the mission index). Raises ``MapError`` / ``ConfigError`` for a bad map / policy."""

    def __init__(self, map_arg: str, policy: str, overrides=None):
        from stage_planner.runtime.planner_config import load_policy_spec
        from topo_map.loader import ScenarioOverrides, load_map, override_flags
        self.map_arg, self.policy = _abs(map_arg), _abs(policy)
        self.ov = overrides or ScenarioOverrides()
        self.flags = override_flags(self.ov)    # the same overrides for stage-bringup
        # as the records and the report give them
        self.names = {'map': _rel(map_arg), 'policy': _rel(policy), 'overrides': ' '.join(self.flags)}
        self.topo = load_map(self.map_arg, self.ov if self.ov.any() else None)
        self.policy_obj = load_policy_spec(self.policy, self.topo)   # a wrong checkpoint fails here
        self.scenarios = SCENARIOS if self.map_arg == DEFAULT_MAP else []
        self.robots = list(self.topo.robot_names)
        self.edge = list(next(iter(self.topo.vulnerable), self.topo.edges[0]))
        xy = self.topo.positions()
        self.far = (float(xy[:, 0].max()) + 8.0, float(xy[:, 1].max()) + 8.0)
        self.last_node = int(self.topo.node_ids[-1])

    def scenario(self, i: int) -> str:
        return self.scenarios[i % len(self.scenarios)] if self.scenarios else ''

    def label(self, i: int) -> str:
        return os.path.basename(self.scenario(i)) if self.scenarios else f'seed {i}'

    def bringup_cmd(self, i: int, out: str, mission_id: str):
        where = ['--scenario', self.scenario(i)] if self.scenarios else ['--seed', str(i)]
        return [sys.executable, '-m', 'stage_planner.bringup.cli', '--map', self.map_arg, '--policy', self.policy,
                *self.flags, *where, '--time-scale', str(TIME_SCALE), '--out', out, '--mission-id', mission_id,
                '--timeout', '240']

    def pure_sequence(self, i: int):
        """The pure environment's node ids per team step ``[steps+1][N]`` for mission ``i``."""
        from sim_bridge.sim_core import SimScenario, load_scenario
        from stage_planner.core.env import Scenario
        from stage_planner.core.rollout import rollout_paths
        sc = load_scenario(self.scenario(i), self.topo) if self.scenarios else SimScenario(seed=i)
        paths, _ = rollout_paths(self.topo, self.policy_obj,
                                 Scenario(edge_passable=dict(sc.edge_passable), target_start=sc.target_start,
                                          seed=sc.seed), sc.seed)
        return [list(step) for step in zip(*paths)]


def team_step(out: str) -> int:
    try:
        with open(os.path.join(out, 'episode.jsonl')) as f:
            return sum(1 for line in f if '"robots"' in line) - 1
    except OSError:
        return -1


def wait(pred, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.1)
    return False


class Injector:
    """A node on the mission's domain that publishes the forged / jumping messages."""

    def __init__(self, domain: int):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy, self.ctx = rclpy, rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('fault_injector', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def publish(self, topic: str, msgs, qos, typ) -> None:
        pub = self.node.create_publisher(typ, topic, qos)
        wait(lambda: pub.get_subscription_count() > 0, 10)
        for m in msgs:
            pub.publish(m)
            self.ex.spin_once(timeout_sec=0.05)
        self.ex.spin_once(timeout_sec=0.5)

    def odom_jump(self, robot: str, far) -> None:
        from nav_msgs.msg import Odometry
        from stage_msgs_py import topics
        from stage_msgs_py.qos import sensor_qos
        msgs = []
        for _ in range(5):
            m = Odometry()
            m.header.frame_id = 'odom'
            m.pose.pose.position.x, m.pose.pose.position.y = far          # far from the robot
            m.pose.pose.orientation.w = 1.0
            msgs.append(m)
        self.publish(topics.odom(robot), msgs, sensor_qos(), Odometry)

    def forged(self, setup: 'Setup', mission_id: str) -> None:
        from std_msgs.msg import String
        from stage_msgs_py import topics
        from stage_msgs_py.qos import shared_state_qos
        stranger = next(f'intruder{k}' for k in range(100) if f'intruder{k}' not in setup.robots)
        edge = {'v': 1, 'kind': 'edge_status', 'edge': setup.edge, 'status': 'passable', 'reporter': stranger,
                'stamp': 1.0, 'source': 'operator', 'mission': mission_id}
        big = dict(edge, reporter=setup.robots[0], source='probe', note='x' * 20000)
        state = {'v': 1, 'kind': 'robot_state', 'robot': setup.robots[-1], 'node': setup.last_node,
                 'goal': setup.last_node, 'step': 50, 'mode': 'arrived', 'alive': True, 'stamp': 1.0,
                 'mission': mission_id}
        found = {'v': 1, 'kind': 'target_found', 'robot': stranger, 'node': setup.last_node, 'stamp': 1.0,
                 'mission': mission_id}
        q = shared_state_qos()
        self.publish(topics.EDGE_STATUS, [String(data=json.dumps(edge)), String(data=json.dumps(big)),
                                          String(data='{not json')], q, String)
        self.publish(topics.ROBOT_STATE, [String(data=json.dumps(state))], q, String)
        self.publish(topics.TARGET_FOUND, [String(data=json.dumps(found))], q, String)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def check_records(out: str, killed: bool, robots):
    """``(node sequence, log complete, bag readable)`` of a finished mission's outputs."""
    seq, whole = [], True
    try:
        with open(os.path.join(out, 'episode.jsonl')) as f:
            recs = []
            for line in f:
                if line.strip():
                    try:
                        recs.append(json.loads(line))
                    except ValueError:
                        whole = False
    except OSError:
        recs, whole = [], False
    seq = [[r['robots'][n] for n in robots] for r in recs if 'robots' in r]
    complete = whole and bool(recs) and (killed or recs[-1].get('event') == 'end')
    try:
        from sim_bridge.bag_writer import read_bag
        readable = len(read_bag(os.path.join(out, 'bag'))) > 0
    except Exception:  # noqa: BLE001 -- any failure to read is what is measured
        readable = False
    return seq, complete, readable


def false_reports(out: str, since_wall: float) -> int:
    """Edge reports ('reporting edge ... blocked') in the planners' logs stamped after ``since_wall``."""
    n = 0
    logs = os.path.join(out, 'logs')
    for name in os.listdir(logs) if os.path.isdir(logs) else []:
        if 'stage_planner' not in name:
            continue
        with open(os.path.join(logs, name), errors='replace') as f:
            for line in f:
                m = re.search(r'\[(\d+\.\d+)\]', line)
                if 'reporting edge' in line and m and float(m.group(1)) >= since_wall:
                    n += 1
    return n


def run_mission(setup: Setup, i: int, fault: str, work: str, domain: int) -> dict:
    from stage_planner.core.machine import git_commit
    out = os.path.join(work, f'm{i:03d}')
    mission_id = f'fault-{i:03d}'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    for d in (out, out + '_second'):       # a rerun: an old episode.jsonl would read as this mission's progress
        shutil.rmtree(d, ignore_errors=True)
    t0 = time.monotonic()
    proc = subprocess.Popen(setup.bringup_cmd(i, out, mission_id) + ['--restarts', '3'], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pids, lines = {}, []

    def pump():
        for line in proc.stdout:   # quiet bringup: its start lines and the summary (stdout when captured)
            lines.append(line.rstrip('\n'))
            m = PID_RE.search(line)
            if m:
                pids[m.group(1)] = int(m.group(2))
    import threading
    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    died_at, second = None, None
    reached = wait(lambda: team_step(out) >= 2 or proc.poll() is not None, 120)
    if reached and proc.poll() is None and fault != 'none':
        if fault == 'planner_kill':
            os.kill(pids[f'{setup.robots[-1]}/stage_planner'], signal.SIGKILL)
        elif fault in ('sim_sigint', 'sim_kill'):
            died_at = time.time()
            os.kill(pids['sim_bridge'], signal.SIGINT if fault == 'sim_sigint' else signal.SIGKILL)
        elif fault in ('odom_dropout', 'planner_stall'):
            pid = pids['sim_bridge' if fault == 'odom_dropout' else f'{setup.robots[-1]}/stage_planner']
            os.kill(pid, signal.SIGSTOP)
            time.sleep(3.0)
            os.kill(pid, signal.SIGCONT)
        elif fault == 'map_server_kill':
            os.kill(pids['map_server'], signal.SIGKILL)
        elif fault == 'other_mission':
            # the first mission's sim is held (its clock stops, every node stays up) while the second
            # comes up: on a loaded machine the first could otherwise end before the second starts
            os.kill(pids['sim_bridge'], signal.SIGSTOP)
            try:
                second = subprocess.run(setup.bringup_cmd(i, out + '_second', f'other-{i:03d}'), env=env,
                                        capture_output=True, text=True, timeout=240)
            finally:
                os.kill(pids['sim_bridge'], signal.SIGCONT)
        else:
            inj = Injector(domain)
            try:
                inj.odom_jump(setup.robots[0], setup.far) if fault == 'odom_jump' else inj.forged(setup, mission_id)
            finally:
                inj.close()
    try:
        code = proc.wait(timeout=300)
    except subprocess.TimeoutExpired:
        proc.kill()
        code = proc.wait()
    reader.join(timeout=10)      # bringup's last lines (its summary) are still in the pipe
    seq, complete, readable = check_records(out, fault == 'sim_kill', setup.robots)
    summary = next((l for l in reversed(lines) if l.startswith('stage-bringup: mission')), lines[-1] if lines else '')
    rec = {'mission': i, 'fault': fault, 'scenario': setup.label(i), **setup.names, 'exit': code, 'summary': summary,
           'equals_pure_env': seq == setup.pure_sequence(i), 'log_complete': complete, 'bag_readable': readable,
           'false_reports': false_reports(out, died_at) if died_at else 0, 'wall_s': round(time.monotonic() - t0, 1),
           'commit': git_commit()}
    if second is not None:
        rec['second_exit'] = second.returncode
        rec['second_refused'] = second.returncode != 0 and 'another mission' in second.stdout + second.stderr
    if fault in RECOVERABLE:
        rec['passed'] = code == 0 and rec['equals_pure_env'] and rec.get('second_refused', True)
    else:
        rec['passed'] = code == 1 and rec['false_reports'] == 0
    rec['passed'] = bool(rec['passed'] and readable and complete)
    return rec


def command(args, setup: Setup) -> str:
    """The suite's command line as the report gives it (``--map`` / ``--policy`` only when not the default)."""
    extra = ''.join(f' --{k} {setup.names[k]}' for k, v in (('map', DEFAULT_MAP), ('policy', _rel(POLICY)))
                    if setup.names[k] != v) + ''.join(f' {a}' for a in setup.flags)
    return f'python scripts/fault_suite.py{extra} --missions {args.missions}'


def write_report(recs, args, wall: float, setup: Setup) -> None:
    from stage_planner.core.machine import describe, machine_info
    by = {f: [r for r in recs if r['fault'] == f] for f in FAULTS}
    scen = ('the scenario files ' + ', '.join(os.path.basename(x) for x in setup.scenarios) + ' in turn'
            if setup.scenarios else 'edge statuses and target start drawn from the map\'s priors, episode seed = mission index')
    lines = ['# Fault-injection suite (`scripts/fault_suite.py`)', '',
             f'Command: `{command(args, setup)}` (records in '
             f'{os.path.relpath(args.out, REPO)}/runs); machine: {describe()}, load average {machine_info()["loadavg"]}; '
             f'{sum(r["wall_s"] for r in recs) / 60:.1f} min of missions (their records\' wall times; '
             f'{wall / 60:.1f} min in the last invocation).', '',
             f'{len(recs)} missions (map {setup.names["map"]}, {len(setup.robots)} robots '
             f'({", ".join(setup.robots)}), policy {setup.names["policy"]}, {scen}, time scale {TIME_SCALE}, one '
             'process per node, a ROS domain each); what each fault is: the script\'s docstring.', '',
             '| fault | missions | passed | captured = pure env | bags readable | episode logs complete | '
             'false edge reports |', '| --- | --- | --- | --- | --- | --- | --- |']
    for f, rs in by.items():
        if rs:
            lines.append(f'| {f} | {len(rs)} | {sum(r["passed"] for r in rs)} | '
                         f'{sum(r["exit"] == 0 and r["equals_pure_env"] for r in rs)} | '
                         f'{sum(r["bag_readable"] for r in rs)} | {sum(r["log_complete"] for r in rs)} | '
                         f'{sum(r["false_reports"] for r in rs)} |')
    lines += ['', f'**{sum(r["passed"] for r in recs)} of {len(recs)} passed**; unreadable bags: '
              f'{sum(not r["bag_readable"] for r in recs)}; incomplete episode logs: '
              f'{sum(not r["log_complete"] for r in recs)}.', '',
              f'Pass rule: a recoverable fault ({", ".join(f for f in FAULTS if f in RECOVERABLE)}) '
              'ends captured with the pure environment\'s node sequence (other_mission: and the second mission '
              'refused); sim_sigint / sim_kill end with bringup exit 1 and no edge report after the sim died; '
              'every mission: bag readable, episode log whole (with its end record unless the sim was SIGKILLed).',
              '', 'Missions that did not pass:', '']
    bad = [r for r in recs if not r['passed']]
    lines += [f'- m{r["mission"]:03d} {r["fault"]} ({r["scenario"]}): exit {r["exit"]}, {r["summary"]!r}, '
              f'= pure env {r["equals_pure_env"]}, bag {r["bag_readable"]}, log {r["log_complete"]}'
              for r in bad] or ['- none']
    os.makedirs(os.path.dirname(os.path.abspath(args.report)), exist_ok=True)
    with open(args.report, 'w') as f:
        f.write('\n'.join(lines) + '\n')
    with open(os.path.splitext(args.report)[0] + '.json', 'w') as f:
        json.dump({'command': command(args, setup), 'runs': recs}, f, indent=1)


def _setup_words(names: dict) -> str:
    return f'map {names["map"]}, policy {names["policy"]}' + (f', {names["overrides"]}' if names['overrides'] else '')


def _recorded(runs: str) -> dict:
    """``{file name: record}`` of the missions already recorded in ``runs``."""
    out = {}
    for name in sorted(os.listdir(runs)) if os.path.isdir(runs) else []:
        if re.fullmatch(r'm\d{3}\.json', name):
            with open(os.path.join(runs, name)) as f:
                out[name] = json.load(f)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='fault_suite', description='Fault-injection missions (see the docstring).')
    ap.add_argument('--missions', type=int, default=50, help='how many missions (faults in turn; default 50)')
    ap.add_argument('--out', default=os.path.join(REPO, 'results', 'reliability'),
                    help='per-mission records (OUT/runs/mNNN.json: a rerun skips those already there)')
    ap.add_argument('--report', default=os.path.join(REPO, 'results', 'reliability.md'),
                    help='the report (and its .json beside it)')
    ap.add_argument('--work', default=os.path.join(REPO, 'out', 'fault_suite'), help='mission output dirs')
    ap.add_argument('--domain-base', type=int, default=160, help='first ROS_DOMAIN_ID (one per mission, mod 60)')
    ap.add_argument('--map', default=DEFAULT_MAP, help=f'shipped map name or map YAML (default {DEFAULT_MAP})')
    ap.add_argument('--policy', default=POLICY, help='checkpoint, shipped policy name or baseline:<name> for every '
                    f'planner (default {_rel(POLICY)}; it must fit the map and the overrides)')
    from topo_map.loader import add_override_args, overrides_from_args
    add_override_args(ap)
    args = ap.parse_args(argv)
    if args.missions < 1:
        ap.error('--missions must be >= 1')
    if not 0 <= args.domain_base <= 172:
        ap.error('--domain-base must lie in 0..172 (60 domains are used)')
    from stage_planner.runtime.planner_config import ConfigError
    from topo_map.loader import MapError
    try:
        setup = Setup(args.map, args.policy, overrides_from_args(args))
    except (MapError, ConfigError) as e:
        ap.error(str(e))
    runs = os.path.join(args.out, 'runs')
    old = _recorded(runs)
    # records written before they named their setup are the default one's
    default = {'map': DEFAULT_MAP, 'policy': _rel(POLICY), 'overrides': ''}
    other = next((name for name, r in old.items() if {k: r.get(k, v) for k, v in default.items()} != setup.names), None)
    if other:
        theirs = {k: old[other].get(k, v) for k, v in default.items()}
        ap.error(f'{os.path.join(runs, other)} is a mission of {_setup_words(theirs)}, not of '
                 f'{_setup_words(setup.names)}: choose another --out (and --report)')
    os.makedirs(runs, exist_ok=True)
    recs, t0 = [], time.time()
    for i in range(args.missions):
        path = os.path.join(runs, f'm{i:03d}.json')
        if f'm{i:03d}.json' in old:
            recs.append(old[f'm{i:03d}.json'])
            continue
        rec = run_mission(setup, i, FAULTS[i % len(FAULTS)], args.work, args.domain_base + i % 60)
        with open(path, 'w') as f:
            json.dump(rec, f, indent=1)
        recs.append(rec)
        print(f'm{i:03d} {rec["fault"]}: {"pass" if rec["passed"] else "FAIL"} (exit {rec["exit"]}, '
              f'{rec["wall_s"]} s)', flush=True)
        write_report(recs, args, time.time() - t0, setup)
    write_report(recs, args, time.time() - t0, setup)
    return 0


if __name__ == '__main__':
    sys.exit(main())
