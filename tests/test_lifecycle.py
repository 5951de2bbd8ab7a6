"""The planner as a managed (lifecycle) node: the core's pause, the node's transitions over the
lifecycle services (stage-lifecycle), a failed configure, and a mission whose planner is deactivated
and reactivated half-way."""
import dataclasses
import subprocess
import sys
import time

import pytest

from in_process import main_in_process
from stage_msgs_py.health import ERROR, OK, WARN
from stage_planner.planners.baselines import BASELINES
from stage_planner.runtime.health import lifecycle_health
from stage_planner.runtime.parameters import PlannerConfig
from stage_planner.runtime.planner_core import Phase, PlannerCore, RuntimeKnowledge, SendGoal
from stage_planner.ros import lifecycle_cli
from test_integration_ros import team_factory  # noqa: F401 -- the fixture
from test_planner_core import state_text
from topo_map.loader import load_map

CFG = PlannerConfig(robot='robot1', startup_wait_s=0.0, probe_timeout_s=0.5, teammate_timeout_s=5.0,
                    nav_timeout_s=2.0, max_speed=10.0)


def goals(cmds):
    return [c.goal for c in cmds if isinstance(c, SendGoal)]


# ----------------------------------------------------------------------------- the core (pure)
def test_paused_core_sends_no_goal_and_decides_when_resumed():
    topo = load_map('simple_case')
    c = PlannerCore(topo, CFG, RuntimeKnowledge(topo, BASELINES['optimistic']()), now=0.0)
    assert c.set_paused(True, 0.0) == []
    out = c.tick(0.0) + c.on_text('robot_state', state_text('robot2', 2, 0), 0.1)
    assert c.phase == Phase.WAITING and not goals(out)          # the step is ready, but paused
    out = c.tick(5.0)
    assert not goals(out) and any(getattr(x, 'msg', None) is not None for x in out)   # the heartbeat goes on
    (g,) = goals(c.set_paused(False, 5.1))                       # resumed: decides at once
    assert c.phase == Phase.NAVIGATING and g.node_id == 6 and g.step == 1


def test_lifecycle_health_levels():
    assert lifecycle_health('active').level == OK
    assert lifecycle_health('inactive').level == WARN and 'no new goals' in lifecycle_health('inactive').message
    assert lifecycle_health('unconfigured').level == WARN
    bad = lifecycle_health('unconfigured', 'parameter policy: not a PyTorch checkpoint')
    assert bad.level == ERROR and 'configure failed: parameter policy' in bad.message
    assert bad.value('configure_error').startswith('parameter policy')


# ----------------------------------------------------------------------------- the CLI's bad input
@pytest.mark.parametrize('args,needle', [
    (['robot1', 'pause'], "invalid choice: 'pause'"),
    (['robot 1', 'get'], "NODE: 'robot 1' is not a node name"),
    (['/robot1//stage_planner', 'get'], 'is not a node name'),
    (['robot1', 'get', '--timeout', '0'], '--timeout must be in (0, 3600)'),
    (['robot1', 'get', '--timeout', 'soon'], "invalid float value: 'soon'"),
    (['robot1'], 'the following arguments are required: command'),
    (['robot1', 'configure', 'get'], "'get' is a command of its own"),
])
def test_cli_bad_input_one_line_exit_2(args, needle):
    r = main_in_process(lifecycle_cli.main, args)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr


def test_node_name_shorthand():
    assert lifecycle_cli.node_name('robot2') == '/robot2/stage_planner'
    assert lifecycle_cli.node_name('/ns/other_node') == '/ns/other_node'


# ----------------------------------------------------------------------------- over DDS
def _lifecycle(*args, timeout=30):
    r = subprocess.run([sys.executable, '-m', 'stage_planner.ros.lifecycle_cli', *args], capture_output=True,
                       text=True, timeout=timeout + 30)
    return r.returncode, (r.stdout + r.stderr).strip()


@pytest.mark.ros
def test_no_such_node_exits_1_one_line(ros_env):
    code, out = _lifecycle('robot9', 'get', '--timeout', '1')
    assert code == 1 and out.splitlines() == [
        'stage-lifecycle: /robot9/stage_planner did not answer on /robot9/stage_planner/get_state within 1 s '
        '(is it running, same ROS_DOMAIN_ID?)']


@pytest.mark.ros
@pytest.mark.slow
def test_failed_configure_reports_why_and_the_node_stays_up(ros_env, tmp_path):
    """autostart false + a corrupt checkpoint: configure fails with the checkpoint's reason (log and
    /diagnostics), the node stays unconfigured and answers; shutdown ends its process with exit 0."""
    bad = tmp_path / 'bad.pt'
    bad.write_bytes(b'not a checkpoint')
    proc = subprocess.Popen([sys.executable, '-m', 'stage_planner.ros.planner_node', '--ros-args',
                             '-r', '__ns:=/robot1', '-p', 'robot:=robot1', '-p', 'autostart:=false',
                             '-p', f'policy:={bad}'], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert _lifecycle('robot1', 'get') == (0, '/robot1/stage_planner: unconfigured')
        code, out = _lifecycle('robot1', 'configure')
        assert code == 1 and out == ('stage-lifecycle: /robot1/stage_planner refused or failed configure (now '
                                     'unconfigured; its log and /diagnostics say why)'), out
        assert _lifecycle('robot1', 'activate')[0] == 1          # not configured: no activate
        assert _lifecycle('robot1', 'get') == (0, '/robot1/stage_planner: unconfigured')
        assert _lifecycle('robot1', 'shutdown') == (0, '/robot1/stage_planner: finalized')
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        text = proc.communicate()[0]
    assert f'configure failed: parameter policy: {bad}: not a PyTorch checkpoint' in text, text
    assert 'Traceback' not in text


@pytest.mark.ros
@pytest.mark.slow
def test_deactivated_mid_mission_holds_then_the_team_finishes(team_factory):
    """robot2 deactivated after step 2: no new goal from it while inactive, the lockstep team waits
    (no step is recorded), and after activate the mission ends as the pure rollout does."""
    from test_integration_ros import SCN, episode, expected_sequence
    team = team_factory(scenario=SCN['blocked'], time_scale=4.0, with_map_server=False)
    assert team.wait_for(lambda: team.step() >= 2, 90), team.log('sim_bridge')[-5:]
    assert _lifecycle('robot2', 'deactivate') == (0, '/robot2/stage_planner: inactive')
    # the step robot2 was in when it went inactive, by its own log (the sim's record of the team
    # step can lag behind on a loaded machine): at most the goal it was driving to is finished
    import re
    said = [int(m.group(1)) for line in team.log('robot2/stage_planner')
            for m in [re.search(r'inactive: holding, no new goals \(step (\d+)', line)] if m]
    held_at = max([team.step()] + said[-1:])
    n_goals = sum('goal node' in line for line in team.log('robot2/stage_planner'))
    time.sleep(8.0)                                               # 32 s of sim time
    goals_since = sum('goal node' in line for line in team.log('robot2/stage_planner')) - n_goals
    assert goals_since <= 1 and team.step() <= held_at + 1 and not team.ended(), team.log('robot2/stage_planner')[-5:]
    assert _lifecycle('robot2', 'get') == (0, '/robot2/stage_planner: inactive')
    assert _lifecycle('robot2', 'activate') == (0, '/robot2/stage_planner: active')
    assert team.wait_for(team.ended, 90), team.log('robot2/stage_planner')[-10:]
    assert any('mission captured' in line for line in team.log('sim_bridge'))
    seq, _ = episode(team.cfg.out_dir)
    assert seq == expected_sequence('blocked')
    log = team.log('robot2/stage_planner')
    assert any('inactive: holding, no new goals' in line for line in log) and any('active: deciding' in line
                                                                                for line in log)


# ----------------------------------------------------------------------------- bringup as lifecycle manager
def test_managed_bringup_starts_planners_unconfigured():
    from stage_planner.bringup.nodes_spec import BringupConfig, node_list
    specs = node_list(BringupConfig(manage_lifecycle=True))
    planners = [s for s in specs if s.name == 'stage_planner']
    assert planners and all(dict(s.params)['autostart'] is False for s in planners)
    assert all('autostart' not in dict(s.params) for s in specs if s.name != 'stage_planner')
    assert all('autostart' not in dict(s.params) for s in node_list(BringupConfig()))   # default: autostart


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('in_process', [False, True])
def test_bringup_lifecycle_configures_activates_and_ends_as_the_pure_env(tmp_path, ros_env, in_process):
    """--lifecycle: the planners come up unconfigured and the bringup configures and activates them
    (over their lifecycle services in the process bringup), then the mission equals the pure rollout."""
    import os
    from test_integration_ros import POLICY, SCN, episode, expected_sequence
    out = str(tmp_path / 'out')
    r = subprocess.run([sys.executable, '-m', 'stage_planner.bringup.cli', '--lifecycle', '--policy', POLICY,
                        '--scenario', SCN['blocked'], '--time-scale', '10', '--out', out, '--timeout', '120']
                       + (['--in-process'] if in_process else []), capture_output=True, text=True, timeout=240)
    text = r.stdout + r.stderr
    assert r.returncode == 0 and 'mission captured' in text, text[-3000:]
    if not in_process:
        assert 'lifecycle: configure + activate robot1/stage_planner, robot2/stage_planner' in text
    with open(os.path.join(out, 'params', 'robot1_stage_planner.yaml')) as f:
        assert 'autostart: false' in f.read()
    assert any('active: deciding' in line for line in text.splitlines())
    seq, _ = episode(out)
    assert seq == expected_sequence('blocked')


@pytest.mark.ros
@pytest.mark.slow
def test_bringup_lifecycle_failure_ends_the_mission_before_the_sim(tmp_path, ros_env):
    """A planner that fails its configure under manage_lifecycle (a corrupt checkpoint: with
    autostart false the process stays up, unconfigured) ends the mission before the sim starts:
    lifecycle_failed naming the planner, the lifecycle tool's line logged, no episode log."""
    import os
    from stage_planner.bringup import supervisor
    from stage_planner.bringup.mission import summary
    from stage_planner.bringup.nodes_spec import BringupConfig
    from test_integration_ros import SCN
    bad = tmp_path / 'bad.pt'
    bad.write_bytes(b'not a checkpoint')
    out = str(tmp_path / 'out')
    cfg = BringupConfig(policy='baseline:optimistic', scenario=SCN['blocked'], out_dir=out, manage_lifecycle=True,
                        robots=('robot1',), with_map_server=False, planner_params=(('policy', str(bad)),))
    res = supervisor.run(cfg, timeout=60.0, quiet=True, linger_s=0.0)
    assert res['state'] == 'lifecycle_failed' and res['failed'] == 'robot1/stage_planner' and res['exit'] == 1, res
    assert 'did not configure and activate' in summary(res, out)
    assert 'sim_bridge' not in res['exit_codes']                           # the sim never started
    assert not os.path.exists(os.path.join(out, 'episode.jsonl'))
    with open(os.path.join(out, 'logs', 'robot1_stage_planner.log')) as f:
        assert 'configure failed: parameter policy' in f.read()
