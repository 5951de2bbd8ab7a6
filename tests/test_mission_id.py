"""Mission ids: every node of a mission stamps its STAGE messages with the mission's id and takes
those of another mission as not meant for it; a mission started on a ROS domain where another is
live is refused (one line, non-zero exit) and the live one ends as if alone."""
import dataclasses
import os
import subprocess
import sys
import time

import pytest

from stage_msgs_py.codec import MissionStatus, RobotState, to_json
from stage_planner.bringup import mission
from stage_planner.planners.baselines import BASELINES
from stage_planner.runtime.parameters import ConfigError, PlannerConfig, from_mapping
from stage_planner.runtime.planner_core import Fatal, Phase, PlannerCore, Publish, RuntimeKnowledge
from topo_map.loader import load_map

CFG = PlannerConfig(robot='robot1', startup_wait_s=1.0, probe_timeout_s=0.5, max_speed=10.0, mission_id='lab-aaaa0000')


def _core():
    topo = load_map('simple_case')
    return PlannerCore(topo, CFG, RuntimeKnowledge(topo, BASELINES['optimistic']()), now=0.0)


def _state(mission_id, step=0):
    return to_json(RobotState('robot2', 2, 2, step, 'arrived', True, 0.5, mission=mission_id))


def test_a_planner_whose_own_mission_runs_ignores_another_even_before_its_start():
    # its mission's sim clock already runs while the planner waits for its teammates (INIT): a second
    # mission started meanwhile must be the one to refuse, not this one
    c = _core()
    status = MissionStatus(state='running', step=0, capture_time=None, robots=('robot1', 'robot2'), stamp=0.0,
                           mission='lab-aaaa0000', map_hash=c.topo.graph_tag())
    c.on_text('mission_status', to_json(status), 0.05)
    assert c.phase == Phase.INIT
    out = c.on_text('robot_state', _state('other-12345678'), 0.1)
    assert not any(isinstance(x, Fatal) for x in out) and c.phase == Phase.INIT
    assert any("ignored a robot_state of mission 'other-12345678'" in getattr(x, 'text', '') for x in out)
    other = dict(status.__dict__, mission='other-12345678')     # another mission's status is not ours
    (fatal,) = _core().on_text('mission_status', to_json(MissionStatus(**other)), 0.1)
    assert isinstance(fatal, Fatal)


def test_planner_stamps_its_messages_with_the_mission():
    c = _core()
    out = c.tick(0.0) + c.tick(1.5)                            # start-up over: it announces itself
    sent = [x.msg for x in out if isinstance(x, Publish)]
    assert sent and all(m.mission == 'lab-aaaa0000' for m in sent)


def test_another_mission_before_the_start_is_fatal_after_it_ignored():
    c = _core()
    (fatal,) = c.on_text('robot_state', _state('other-12345678'), 0.1)
    assert isinstance(fatal, Fatal) and "another mission ('other-12345678'" in fatal.text
    assert 'ROS_DOMAIN_ID' in fatal.text and c.phase == Phase.INIT

    c = _core()
    c.tick(0.0)
    c.tick(1.5)
    assert c.phase != Phase.INIT
    before = c.snapshot()
    out = c.on_text('robot_state', _state('other-12345678', step=3), 1.6)
    assert c.snapshot() == before and not any(isinstance(x, Fatal) for x in out)
    assert any("ignored a robot_state of mission 'other-12345678'" in getattr(x, 'text', '') for x in out)
    c.on_text('robot_state', _state(''), 1.7)                 # unscoped (a hand-started node): taken
    c.on_text('robot_state', _state('lab-aaaa0000'), 1.8)     # our own mission: taken
    assert c.team['robot2'].heard == 1.8


def test_mission_id_parameter_and_flag_are_checked():
    with pytest.raises(ConfigError, match='parameter mission_id: must be at most 64 characters'):
        from_mapping({'robot': 'robot1', 'mission_id': 'two words'})
    a = mission.parse_args(['--mission-id', 'bad id'])
    assert mission.check_args(a).startswith('--mission-id: must be 1 to 64 characters')
    a = mission.parse_args([])
    cfg = mission.config_from_args(a, '/tmp/x')
    assert cfg.mission_id.startswith('simple_case-') and len(cfg.mission_id) == len('simple_case-') + 8
    assert mission.config_from_args(a, '/tmp/x').mission_id != cfg.mission_id         # one per mission
    from stage_planner.bringup.nodes_spec import node_list
    assert all(s.params['mission_id'] == cfg.mission_id for s in node_list(dataclasses.replace(cfg, out_dir='')))


@pytest.mark.ros
@pytest.mark.slow
def test_second_mission_on_the_domain_is_refused_and_the_first_ends_as_alone(tmp_path, ros_env):
    from loopback import pure_rollout
    from sim_bridge.sim_core import load_scenario
    from stage_planner.runtime.planner_config import load_policy_spec
    from test_integration_ros import SCN, episode
    first, second = str(tmp_path / 'first'), str(tmp_path / 'second')
    common = ['--policy', 'baseline:optimistic', '--scenario', SCN['blocked']]
    # the first mission in real time (~35 s): the second one's nodes take ~15 s to start on a loaded
    # machine, and they must meet the first one still live
    a = subprocess.Popen([sys.executable, '-m', 'stage_planner.bringup.cli', *common, '--time-scale', '1', '--out', first,
                          '--mission-id', 'first-00000001'], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while not os.path.isfile(os.path.join(first, 'episode.jsonl')) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(2.0)                                          # the first mission is under way
        b = subprocess.run([sys.executable, '-m', 'stage_planner.bringup.cli', *common, '--time-scale', '2', '--out', second,
                            '--mission-id', 'second-00000002'], capture_output=True, text=True, timeout=120)
        out_a = a.communicate(timeout=180)[0]
    finally:
        if a.poll() is None:
            a.kill()
    assert b.returncode == 1, (b.stdout[-3000:], b.stderr[-3000:])
    # the refusing node's one line, streamed by bringup with its [label] prefix (the sim or a planner,
    # whichever hears the first mission first), and no traceback
    text = b.stdout + b.stderr
    refusal = [l for l in text.splitlines() if "another mission ('first-00000001'" in l]
    assert refusal and 'give each mission its own ROS_DOMAIN_ID' in refusal[0], text[-3000:]
    assert 'Traceback' not in text and 'mission captured' not in text
    assert a.returncode == 0 and 'mission captured' in out_a, out_a[-3000:]
    topo = load_map('simple_case')
    sc = load_scenario(SCN['blocked'], topo)
    seq, _ = episode(first)
    assert seq == pure_rollout(topo, load_policy_spec('baseline:optimistic', topo), sc, sc.seed)
    from sim_bridge.bag_writer import read_bag
    recorded = [m.data for _, typ, _, m in read_bag(os.path.join(first, 'bag')) if typ == 'std_msgs/msg/String']
    assert any('first-00000001' in t for t in recorded)
    assert not any('second-00000002' in t for t in recorded)       # the other mission stays out of the bag


@pytest.mark.ros
@pytest.mark.slow
def test_sim_publishes_no_clock_while_its_team_connects(ros_env):
    """A sim still waiting for its planners publishes no /clock (a sim about to refuse must not set a
    live mission's clock back); with team_wait_s 0 (no planners to wait for) it ticks at once."""
    from in_process import sim_with_probe
    from rosgraph_msgs.msg import Clock
    from stage_msgs_py import topics
    from stage_msgs_py.qos import clock_qos

    for wait_s, expect in ((30.0, False), (0.0, True)):
        with sim_with_probe(team_wait_s=wait_s) as (sim, probe, ex):
            got = []
            probe.create_subscription(Clock, topics.CLOCK, got.append, clock_qos())
            end = time.monotonic() + 3.0
            while time.monotonic() < end and not got:
                ex.spin_once(timeout_sec=0.05)
            assert bool(got) == expect, (wait_s, len(got))


@pytest.mark.ros
@pytest.mark.slow
def test_sim_refuses_another_mission_heard_just_after_its_planners_matched(ros_env):
    """Another mission's planners use the same goal_pose topics, and its latched MissionStatus can
    arrive after their publishers were matched: within team_settle_s the sim still refuses (no
    /clock); with team_settle_s 0 its clock has started by then and it only warns."""
    from in_process import sim_with_probe
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock
    from stage_msgs_py import topics
    from stage_msgs_py.node_runner import MissionConflict
    from stage_msgs_py.qos import clock_qos, command_qos
    from stage_msgs_py.ros import make_publisher

    status = MissionStatus(state='running', step=3, capture_time=None, robots=('robot1', 'robot2'), stamp=1.0,
                           mission='other-12345678', map_hash=load_map('simple_case').graph_tag())
    for settle_s, refuses in ((2.0, True), (0.0, False)):
        with sim_with_probe(team_wait_s=30.0, team_settle_s=settle_s, mission_id='mine-00000001') as (sim, probe, ex):
            clocks = []
            probe.create_subscription(Clock, topics.CLOCK, clocks.append, clock_qos())
            goals = [probe.create_publisher(PoseStamped, topics.goal_pose(r), command_qos()) for r in ('robot1', 'robot2')]
            end = time.monotonic() + 10.0
            while time.monotonic() < end and not all(sim.goal_subs[r].get_publisher_count() for r in ('robot1', 'robot2')):
                ex.spin_once(timeout_sec=0.05)
            assert all(g.get_subscription_count() for g in goals)
            late = time.monotonic() + 0.5                      # the other mission's status comes 0.5 s later
            while time.monotonic() < late:
                ex.spin_once(timeout_sec=0.05)
            make_publisher(probe, 'mission_status').publish(status)
            raised = None
            end = time.monotonic() + 3.0
            try:
                while time.monotonic() < end:
                    ex.spin_once(timeout_sec=0.05)
            except MissionConflict as e:
                raised = e
            assert (raised is not None) == refuses, (settle_s, raised, len(clocks))
            assert bool(clocks) == (not refuses)
            if refuses:
                assert "another mission ('other-12345678'" in str(raised)
