"""The STAGE runtime over real DDS: map server + one planner process per robot + sim bridge, each a
subprocess on the test's own ROS domain (ros_env), the sim time-scaled.

Policy: policies/simple_case/p05.pt when present (the trained actor), else the optimistic baseline.
"""
import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from loopback import pure_rollout
from sim_bridge.sim_core import load_scenario
from stage_planner.bringup import supervisor as bringup
from stage_planner.bringup.nodes_spec import BringupConfig, command, node_list, params_yaml
from stage_planner.runtime.planner_config import load_policy_spec
from topo_map.loader import load_map

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))
TRAINED = os.path.join(ROOT, 'policies', 'simple_case', 'p05.pt')
POLICY = TRAINED if os.path.isfile(TRAINED) else 'baseline:optimistic'
SCN = {name: os.path.join(ROOT, 'sim_bridge', 'config', f'simple_{name}.yaml')
       for name in ('passable', 'blocked', 'watchdog')}

pytestmark = pytest.mark.ros


def expected_sequence(scenario: str):
    topo = load_map('simple_case')
    sc = load_scenario(SCN[scenario], topo)
    return pure_rollout(topo, load_policy_spec(POLICY, topo), sc, sc.seed)


def episode(out_dir):
    with open(os.path.join(out_dir, 'episode.jsonl')) as f:
        recs = [json.loads(l) for l in f if l.strip()]
    steps = [r for r in recs if 'step' in r and 'robots' in r]
    return [[r['robots'][n] for n in ('robot1', 'robot2')] for r in steps], recs


def captured_mission(tmp_path, timeout: float, **cfg):
    """One stage-bringup mission (a process per node) with ``BringupConfig(**cfg)`` that must end
    captured: ``(robot1/robot2 node sequence, episode records, out dir)``."""
    out = str(tmp_path / 'out')
    res = bringup.run(BringupConfig(out_dir=out, **cfg), timeout=timeout, quiet=True, linger_s=0.2)
    assert res['state'] == 'captured', res
    seq, recs = episode(out)
    return seq, recs, out


class Team:
    """The node list started as subprocesses (as stage-bringup does), with captured logs."""

    def __init__(self, cfg: BringupConfig):
        self.cfg, self.children, self.lines = cfg, {}, {}
        self.lock = threading.Lock()
        for s in node_list(cfg):
            self.start(s)

    def start(self, spec):
        label = spec.label
        pfile = os.path.join(self.cfg.out_dir, 'params', label.replace('/', '_') + '.yaml')
        os.makedirs(os.path.dirname(pfile), exist_ok=True)
        with open(pfile, 'w') as f:
            f.write(params_yaml(spec))
        log = os.path.join(self.cfg.out_dir, 'logs', label.replace('/', '_') + f'.{len(self.lines.get(label, []))}.log')
        os.makedirs(os.path.dirname(log), exist_ok=True)
        self.lines.setdefault(label, [])
        self.children[label] = bringup.Child(spec, command(spec, pfile, sys.executable), log, self._sink)

    def _sink(self, child, line):
        with self.lock:
            self.lines[child.spec.label].append(line)

    def log(self, label):
        with self.lock:
            return list(self.lines[label])

    def wait_for(self, pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(0.05)
        return False

    def step(self):
        try:
            seq, _ = episode(self.cfg.out_dir)
            return len(seq) - 1
        except (OSError, ValueError):
            return -1

    def ended(self):
        return any('mission captured' in l or 'mission timeout' in l for l in self.log('sim_bridge'))

    def stop(self):
        bringup.stop_all(list(self.children.values()))


@pytest.fixture
def team_factory(tmp_path, ros_env):
    teams = []

    def make(**kw):
        kw.setdefault('policy', POLICY)
        kw.setdefault('out_dir', str(tmp_path / f'run{len(teams)}'))
        t = Team(BringupConfig(**kw))
        teams.append(t)
        return t
    yield make
    for t in teams:
        t.stop()


# ----------------------------------------------------------------------------- missions
@pytest.mark.slow
@pytest.mark.parametrize('scenario', ['passable', 'blocked'])
def test_bringup_mission_equals_pure_env(tmp_path, ros_env, scenario):
    out = str(tmp_path / 'out')
    cfg = BringupConfig(policy=POLICY, scenario=SCN[scenario], time_scale=20.0, out_dir=out)
    res = bringup.run(cfg, timeout=60.0, quiet=True, linger_s=0.5)
    assert res['state'] == 'captured', res
    seq, recs = episode(out)
    assert seq == expected_sequence(scenario)
    assert recs[-1]['event'] == 'end' and recs[-1]['capture_time'] == len(seq) - 1
    assert all(code in (0, -2, 130) for code in res['exit_codes'].values()), res['exit_codes']  # clean SIGINT
    # the bag recorded every stage topic
    from sim_bridge.bag_writer import read_bag
    topics = {t for t, *_ in read_bag(os.path.join(out, 'bag'))}
    assert {'/stage/robot_state', '/stage/mission_status', '/robot1/odom', '/robot2/goal_pose',
            '/stage/edge_status'} <= topics
    ends = [[s[i] for s in seq][-3:] for i in range(2)]         # each robot's last three nodes
    if scenario == 'blocked':      # nobody crosses the blocked shortcut; someone takes the long way round
        assert [3, 16, 17] not in ends and any(8 in [s[i] for s in seq] for i in range(2))
    else:                          # a robot crosses the revealed shortcut to the target
        assert [3, 16, 17] in ends


@pytest.mark.slow
def test_planner_killed_and_restarted_recovers(team_factory):
    # timeouts are sim seconds (time scale 4): the teammates and the sim wait 30 wall seconds for the
    # restart, which on a loaded machine can take over 10 s
    team = team_factory(scenario=SCN['blocked'], time_scale=4.0, with_map_server=False,
                        planner_params=(('teammate_timeout_s', 120.0),), sim_params=(('robot_timeout_s', 120.0),))
    assert team.wait_for(lambda: team.step() >= 5, 60), team.log('sim_bridge')[-5:]
    old = team.children['robot2/stage_planner']
    os.killpg(old.proc.pid, signal.SIGKILL)
    old.proc.wait(10)
    step_at_kill = team.step()
    time.sleep(1.0)
    spec = [s for s in node_list(team.cfg) if s.label == 'robot2/stage_planner'][0]
    # give discovery time on a loaded machine (start-up ends as soon as the teammate is heard)
    spec = dataclasses.replace(spec, parameters=tuple(sorted({**spec.params, 'startup_wait_s': 40.0}.items())))
    team.lines['robot2/stage_planner'] = []
    team.start(spec)
    assert team.wait_for(team.ended, 90), team.log('robot2/stage_planner')[-10:]
    log = team.log('robot2/stage_planner')
    resumed = [l for l in log if 'resuming at step' in l]
    assert resumed, (step_at_kill, log[-15:], team.log('sim_bridge')[-10:])
    assert int(resumed[0].split('resuming at step ')[1].split(',')[0]) >= step_at_kill - 1
    # the reveal robot2 itself made before dying came back over DDS (relayed by robot1), and robot1's state
    startup = [l for l in log if 'at start-up received reveals' in l][0]
    assert '[3, 16] blocked' in startup and 'robot1 step' in startup
    assert any('mission captured' in l for l in team.log('sim_bridge'))
    seq, _ = episode(team.cfg.out_dir)
    assert seq == expected_sequence('blocked')


class Bringup:
    """``stage-bringup`` (the process bringup) as a subprocess, its output lines collected (its own
    and its children's, which it streams with a ``[label]`` prefix)."""

    def __init__(self, args):
        self.lines, self.lock = [], threading.Lock()
        self.proc = subprocess.Popen([sys.executable, '-m', 'stage_planner.bringup.cli', *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self):
        for line in self.proc.stdout:
            with self.lock:
                self.lines.append(line.rstrip('\n'))

    def starts(self, label):
        """``[(pid, command)]`` of every start of ``label`` bringup logged."""
        with self.lock:
            hits = [l.split(' (pid ', 1)[1] for l in self.lines if l.startswith(f'stage-bringup: start {label} (pid ')]
        return [(int(h.split(')', 1)[0]), h.split('): ', 1)[1]) for h in hits]

    def wait(self, timeout):
        try:
            code = self.proc.wait(timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait(30)
        self.thread.join(5)
        return code, '\n'.join(self.lines)


@pytest.mark.slow
def test_bringup_restarts_a_killed_planner_same_capture(tmp_path, ros_env):
    """A planner SIGKILLed mid-mission under stage-bringup is started again with the same command
    line, resumes from its state file, and the team ends with the pure environment's capture."""
    out = str(tmp_path / 'out')
    # real time: the teammates' and the sim's patience (30 s) outlasts a restart on a loaded machine
    # (starting a planner process can take 10 s there)
    b = Bringup(['--policy', POLICY, '--scenario', SCN['blocked'], '--time-scale', '1', '--no-map-server',
                 '--out', out, '--timeout', '240'])
    step = lambda: len(episode(out)[0]) - 1 if os.path.isfile(os.path.join(out, 'episode.jsonl')) else -1  # noqa: E731
    end = time.monotonic() + 120
    while time.monotonic() < end and step() < 4 and b.proc.poll() is None:
        time.sleep(0.1)
    assert step() >= 4 and b.starts('robot2/stage_planner'), b.lines[-10:]
    (pid, cmd), = b.starts('robot2/stage_planner')
    os.killpg(pid, signal.SIGKILL)
    code, text = b.wait(240)
    assert code == 0 and 'stage-bringup: mission captured' in text, text[-3000:]
    assert ('stage-bringup: robot2/stage_planner exited with signal SIGKILL before the end of the mission: '
            'restart 1 of 3') in text
    starts = b.starts('robot2/stage_planner')
    assert len(starts) == 2 and starts[1][1] == cmd and starts[1][0] != pid
    assert len(b.starts('robot1/stage_planner')) == 1 and len(b.starts('sim_bridge')) == 1
    with open(os.path.join(out, 'logs', 'robot2_stage_planner.log')) as f:
        log = f.read()       # both processes' lines, the restarted one's after the killed one's
    assert 'resuming at step' in log and log.count('planner config:') == 2
    seq, recs = episode(out)
    assert seq == expected_sequence('blocked') and recs[-1]['capture_time'] == len(seq) - 1


@pytest.mark.slow
def test_watchdog_reports_edge_the_sim_refuses(team_factory, tmp_path):
    # physically block the (non-vulnerable) edge robot2's policy drives second, wherever it goes
    path2 = [s[1] for s in expected_sequence('passable')]
    a, b = path2[1], path2[2]
    assert a != b and sorted((a, b)) != [3, 16]
    scn = tmp_path / 'watchdog.yaml'
    scn.write_text(open(SCN['watchdog']).read().replace('[5, 8]', f'[{a}, {b}]'))
    team = team_factory(scenario=str(scn), time_scale=10.0, with_map_server=False)
    assert team.wait_for(team.ended, 90)
    log = '\n'.join(team.log('robot2/stage_planner'))
    assert 're-sending the goal' in log and f'reporting edge [{a}, {b}] blocked' in log
    # robot1 learnt it over DDS
    from sim_bridge.bag_writer import read_bag
    team.stop()
    payloads = [m.data for t, _, _, m in read_bag(os.path.join(team.cfg.out_dir, 'bag')) if t == '/stage/edge_status']
    wd = [json.loads(p) for p in payloads if '"watchdog"' in p]
    assert wd and wd[0]['edge'] == sorted((a, b)) and wd[0]['status'] == 'blocked'


# ----------------------------------------------------------------------------- bad input
def _publish_bad_messages():
    """Publish malformed / unknown-edge / unknown-robot / conflicting messages on every shared topic
    and bad odometry to robot1, from an rclpy node of our own."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from std_msgs.msg import String

    from stage_msgs_py import topics
    from stage_msgs_py.qos import sensor_qos, shared_state_qos
    bad = {
        topics.EDGE_STATUS: ['{oops', '{"v":1,"kind":"edge_status","edge":[1,17],"status":"blocked","reporter":"x","stamp":1}',
                             '{"v":1,"kind":"edge_status","edge":[3,16],"status":"passable","reporter":"x","stamp":1}',
                             '{"v":1,"kind":"edge_status","edge":[3,16],"status":"passable","reporter":"operator",'
                             '"source":"operator","stamp":1}'],
        topics.ROBOT_STATE: ['[1,2]', '{"v":1,"kind":"robot_state","robot":"robot9","node":1,"goal":1,"step":0,'
                                      '"mode":"idle","alive":true,"stamp":1}',
                             '{"v":1,"kind":"robot_state","robot":"robot2","node":5,"goal":5,"step":0,'
                             '"mode":"arrived","alive":true,"stamp":1}'],
        topics.TARGET_FOUND: ['nope', '{"v":1,"kind":"target_found","robot":"robot9","node":17,"stamp":1}',
                              # conflicting: robot1 waits at node 7 in this scenario
                              '{"v":1,"kind":"target_found","robot":"robot1","node":12,"stamp":1}'],
        topics.MISSION_STATUS: ['{}', '{"v":1,"kind":"mission_status","state":"captured","step":1,'
                                      '"capture_time":1,"robots":["robot9"],"stamp":1}'],
    }
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('bad_input_tester', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    th = threading.Thread(target=lambda: _spin(ex, ExternalShutdownException), daemon=True)
    th.start()
    try:
        pubs = {t: node.create_publisher(String, t, shared_state_qos()) for t in bad}
        odom = node.create_publisher(Odometry, topics.odom('robot1'), sensor_qos())
        end = time.monotonic() + 10
        # matched by both planners and the sim's recorder (discovery can take a few seconds here)
        while time.monotonic() < end and min(p.get_subscription_count() for p in pubs.values()) < 3:
            time.sleep(0.05)
        for t, texts in bad.items():
            for text in texts:
                pubs[t].publish(String(data=text))
        for x, y in ((float('nan'), 0.0), (500.0, 2.0)):
            m = Odometry()
            m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.orientation.w = x, y, 1.0
            odom.publish(m)
        time.sleep(2.0)
    finally:
        ex.shutdown()
        th.join(5)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _spin(ex, ext):
    try:
        ex.spin()
    except (KeyboardInterrupt, ext):
        pass


@pytest.mark.slow
def test_bad_messages_rejected_and_change_nothing(team_factory):
    team = team_factory(scenario=SCN['blocked'], time_scale=3.0, with_map_server=False)
    assert team.wait_for(lambda: team.step() >= 4, 60)    # (3,16) revealed blocked at step 3
    _publish_bad_messages()
    assert team.wait_for(team.ended, 90)
    seq, _ = episode(team.cfg.out_dir)
    assert seq == expected_sequence('blocked')          # nothing the bad messages said changed the mission
    for robot in ('robot1', 'robot2'):
        log = '\n'.join(team.log(f'{robot}/stage_planner'))
        for needle in ('rejected message: edge_status: not valid JSON', "unknown robot 'robot9'",
                       'is not an edge of', 'says passable but it is known blocked', 'is neither a robot of',
                       'rejected message: robot_state', 'rejected message: target_found',
                       'rejected message: mission_status', 'rejected target_found: robot1 is not at'):
            assert needle in log, (robot, needle)
        # a conflicting state (robot2 at node 5 at step 0) reaches robot1; robot2 ignores its own name
        assert ('rejected robot_state from robot2' in log) == (robot == 'robot1')
    assert 'ignored odometry' in '\n'.join(team.log('robot1/stage_planner'))


@pytest.mark.slow
def test_bringup_wall_timeout_stops_everything(tmp_path, ros_env):
    """--timeout before the mission ends: exit 1, every child stopped by SIGINT (no SIGKILL needed)."""
    cfg = BringupConfig(policy='baseline:optimistic', scenario=SCN['blocked'], time_scale=0.2,
                        out_dir=str(tmp_path / 'out'), with_map_server=False)
    t0 = time.monotonic()
    res = bringup.run(cfg, timeout=5.0, quiet=True)
    assert res['state'] == 'wall_timeout' and res['exit'] == 1
    assert all(code is not None and code != -9 for code in res['exit_codes'].values()), res['exit_codes']
    # a hang guard, not a speed check: on a loaded machine node start-up alone can take tens of seconds
    assert time.monotonic() - t0 < 90


@pytest.mark.slow
def test_bringup_reused_out_dir_starts_a_new_mission(tmp_path, ros_env):
    out = str(tmp_path / 'out')
    cfg = BringupConfig(policy='baseline:optimistic', scenario=SCN['passable'], time_scale=20.0, out_dir=out,
                        with_map_server=False)
    for _ in range(2):
        res = bringup.run(cfg, timeout=60.0, quiet=True, linger_s=0.2)
        assert res['state'] == 'captured'
        seq, recs = episode(out)
        assert seq == pure_rollout(load_map('simple_case'), load_policy_spec('baseline:optimistic', None),
                                   load_scenario(SCN['passable'], load_map('simple_case')), 0)
        assert sum(1 for r in recs if r.get('event') == 'end') == 1


@pytest.mark.slow
def test_office_four_robots_equals_pure_env(tmp_path, ros_env):
    """Team-size override through every node (map server, 4 planners, sim), statuses and target drawn
    from the priors with the seed."""
    _mission_equals_pure_env(tmp_path, 'office', 'baseline:optimistic', seed=3, num_robots=4)


@pytest.mark.slow
def test_real_time_reveal_by_arriving_robot_equals_pure_env(tmp_path, ros_env):
    """Time scale 1 (real time): robot2 reveals (3,16) on arriving at node 3, and the planners'
    probe_timeout_s (0.15 s) is shorter than the ~0.3 s the sim robot needs from the arrival radius to
    the node itself. The probe must come with the arrival (the sim probes within the arrival radius),
    and the team's next decision must include it (planners announce an arrival only after its
    probe, teammates wait for the reveal of a node just announced): the run equals the pure env."""
    seq, recs, out = captured_mission(tmp_path, 60.0, policy='baseline:optimistic', scenario=SCN['passable'],
                                      time_scale=1.0, with_map_server=False,
                                      planner_params=(('probe_timeout_s', 0.15),))
    topo = load_map('simple_case')
    assert seq == pure_rollout(topo, load_policy_spec('baseline:optimistic', topo),
                               load_scenario(SCN['passable'], topo), 0)
    revealed = [r['step'] for r in recs if r.get('reveals')]
    assert revealed and revealed[0] >= 1 and seq[revealed[0]][1] == 3      # by robot2, arriving at node 3
    logs = ''.join(open(os.path.join(out, 'logs', f'{r}_stage_planner.log')).read() for r in ('robot1', 'robot2'))
    assert 'no probe result' not in logs and 'no reveal' not in logs


@pytest.mark.slow
def test_two_planners_with_lookahead_agree_with_the_pure_env(tmp_path, ros_env):
    """Each planner runs the lookahead (planner parameter lookahead_samples) over the optimistic
    baseline from its own copy of the team's knowledge; the robots' moves must be the ones of the
    pure environment with the same lookahead policy, which on this scenario differ from the base's
    (so a planner that dropped the lookahead, or two planners that scored it from different views,
    would fail)."""
    topo = load_map('simple_case')
    sc = load_scenario(SCN['blocked'], topo)
    want = pure_rollout(topo, load_policy_spec('baseline:optimistic', topo, 4), sc, sc.seed)
    assert want != pure_rollout(topo, load_policy_spec('baseline:optimistic', topo), sc, sc.seed)
    seq, recs, _ = captured_mission(tmp_path, 90.0, policy='baseline:optimistic', scenario=SCN['blocked'],
                                    time_scale=10.0, with_map_server=False,
                                    planner_params=(('lookahead_samples', 4),))
    assert seq == want
    assert recs[-1]['capture_time'] == len(want) - 1


def _made_up_map(path):
    """A map no file of the repository holds: a 3 x 4 grid with ids from 101, two vulnerable edges,
    three robots with names other than robotN starting apart, a random-walk target."""
    ids = [[101 + 4 * r + c for c in range(4)] for r in range(3)]
    nodes = [{'id': ids[r][c], 'x': 1.5 * c, 'y': 1.5 * r} for r in range(3) for c in range(4)]
    edges = [[ids[r][c], ids[r][c + 1]] for r in range(3) for c in range(3)] \
        + [[ids[r][c], ids[r + 1][c]] for r in range(2) for c in (0, 3)] + [[ids[0][1], ids[1][1]]]
    doc = {'format': 'stage_topo_map', 'version': 1, 'name': 'made_up_grid', 'frame_id': 'map',
           'arrival_radius': 0.3, 'nodes': nodes, 'edges': edges,
           'vulnerable_edges': [{'edge': [ids[0][1], ids[1][1]], 'p': 0.4}, {'edge': [ids[1][2], ids[1][3]], 'p': 0.6}],
           'scenario': {'robots': [{'name': 'scout', 'start': ids[0][0]}, {'name': 'hauler_2', 'start': ids[2][0]},
                                   {'name': 'Crane', 'start': ids[0][3]}],
                        'target_prior': {ids[1][1]: 0.4, ids[2][2]: 0.3, ids[1][2]: 0.3},
                        'target_motion': {'model': 'random_walk'}, 'horizon': 25}}
    import yaml
    with open(path, 'w') as f:
        yaml.safe_dump(doc, f)
    return str(path)


def _mission_equals_pure_env(tmp_path, map_path, policy, seed, **overrides):
    from sim_bridge.sim_core import SimScenario
    from topo_map.loader import overrides_from_params
    out = str(tmp_path / 'out')
    cfg = BringupConfig(map=map_path, policy=policy, seed=seed, time_scale=20.0, out_dir=out, **overrides)
    res = bringup.run(cfg, timeout=90.0, quiet=True, linger_s=0.2)
    assert res['state'] in ('captured', 'timeout'), res
    ov = overrides_from_params(cfg.passable_prob, cfg.num_robots, cfg.horizon)
    topo = load_map(map_path, ov if ov.any() else None)
    with open(os.path.join(out, 'episode.jsonl')) as f:
        recs = [json.loads(l) for l in f if l.strip()]
    seq = [[r['robots'][n] for n in topo.robot_names] for r in recs if 'robots' in r]
    assert seq == pure_rollout(topo, load_policy_spec(policy, topo), SimScenario(seed=seed), seed)
    return topo, out


@pytest.mark.slow
def test_made_up_map_three_named_robots_equals_pure_env(tmp_path, ros_env):
    """A map written by the test (ids from 101, robots 'scout', 'hauler_2', 'Crane', random-walk target):
    every node takes it from the path, each robot's topics live under its own name, and the mission is
    the pure environment's."""
    path = _made_up_map(tmp_path / 'grid.yaml')
    topo, out = _mission_equals_pure_env(tmp_path, path, 'baseline:optimistic', seed=6)   # 10 moves
    from sim_bridge.bag_writer import read_bag
    topics = {t for t, *_ in read_bag(os.path.join(out, 'bag'))}
    assert {f'/{r}/{leaf}' for r in ('scout', 'hauler_2', 'Crane') for leaf in ('odom', 'goal_pose')} <= topics


@pytest.mark.slow
def test_unshipped_map_with_its_learned_policy_equals_pure_env(tmp_path, ros_env):
    """results/learner_trials/own_wings20.yaml (not a shipped map) with the actor trained on it, at the
    prior it was trained for (a scenario override through every node)."""
    trials = os.path.join(ROOT, 'results', 'learner_trials')
    policy = os.path.join(trials, 'own_wings20_p08.pt')
    _mission_equals_pure_env(tmp_path, os.path.join(trials, 'own_wings20.yaml'), policy, seed=1,   # 9 moves
                             passable_prob=0.8)
