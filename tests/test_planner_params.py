"""Planner parameters: validation (pure) and the node's ONE-line stderr + non-zero exit per bad value."""
import os
import subprocess
import sys

import pytest
from in_process import first_case_fast

from stage_planner.runtime.parameters import ConfigError, PlannerConfig, from_mapping, validate
from stage_planner.runtime.planner_config import load_map_for, load_policy_spec


def test_defaults_validate_and_log_line():
    cfg = from_mapping({'robot': 'robot1'})
    assert cfg.timing == 'lockstep' and cfg.goal_backend == 'pose_topic'
    assert 'robot=' in cfg.log_line() and '\n' not in cfg.log_line()
    assert load_map_for(cfg).name == 'simple_case'


@pytest.mark.parametrize('values,needle', [
    ({'robot': ''}, 'parameter robot'),
    ({'robot': 'robot1', 'timing': 'sometimes'}, 'parameter timing'),
    ({'robot': 'robot1', 'nav_timeout_s': -1.0}, 'parameter nav_timeout_s'),
    ({'robot': 'robot1', 'teammate_timeout_s': 0.0}, 'parameter teammate_timeout_s'),
    ({'robot': 'robot1', 'probe_timeout_s': float('nan')}, 'parameter probe_timeout_s'),
    ({'robot': 'robot1', 'policy': '/no/such.pt'}, 'parameter policy'),
    ({'robot': 'robot1', 'goal_backend': 'carrier_pigeon'}, 'parameter goal_backend'),
    ({'robot': 'robot1', 'nav_timeout_s': 'soon'}, 'parameter nav_timeout_s'),
    ({'robot': 'robot1', 'num_robots': -1}, 'parameter num_robots'),
    ({'robot': 'robot1', 'bogus': 1}, 'parameter bogus'),
])
def test_bad_values_one_line(values, needle):
    with pytest.raises(ConfigError) as e:
        from_mapping(values)
    assert str(e.value).startswith(needle) and '\n' not in str(e.value)


def test_int_accepted_for_float():
    assert from_mapping({'robot': 'robot1', 'nav_timeout_s': 5}).nav_timeout_s == 5.0


def test_unknown_robot_and_bad_map(tmp_path):
    with pytest.raises(ConfigError, match="unknown robot 'robot7'"):
        load_map_for(validate(PlannerConfig(robot='robot7')))
    with pytest.raises(ConfigError, match='parameter map'):
        load_map_for(validate(PlannerConfig(robot='robot1', map='no_such_map')))
    bad = tmp_path / 'bad.yaml'
    bad.write_text('format: stage_topo_map\nversion: 1\n')
    with pytest.raises(ConfigError, match='parameter map: .*missing required field'):
        load_map_for(validate(PlannerConfig(robot='robot1', map=str(bad))))


def test_num_robots_override_adds_robots():
    topo = load_map_for(validate(PlannerConfig(robot='robot3', map='office', num_robots=4)))
    assert len(topo.robot_names) == 4


def test_policy_specs(tmp_path):
    topo = load_map_for(validate(PlannerConfig(robot='robot1')))
    assert load_policy_spec('baseline:optimistic', topo).name == 'optimistic'
    with pytest.raises(ConfigError, match="unknown planner 'nope'"):
        load_policy_spec('baseline:nope', topo)
    junk = tmp_path / 'junk.pt'
    junk.write_bytes(b'not a checkpoint')
    with pytest.raises(ConfigError) as e:
        load_policy_spec(str(junk), topo)
    assert str(e.value).startswith('parameter policy') and '\n' not in str(e.value)


def test_lookahead_samples_wraps_the_policy_and_is_checked():
    topo = load_map_for(validate(PlannerConfig(robot='robot1')))
    assert load_policy_spec('baseline:optimistic', topo, 4).name == 'lookahead[optimistic, 4]'
    with pytest.raises(ConfigError, match='parameter lookahead_samples: must be an integer >= 0, got -1'):
        validate(PlannerConfig(robot='robot1', lookahead_samples=-1))


# ----------------------------------------------------------------------------- the node itself
def run_node(args, timeout=60):
    cmd = [sys.executable, '-m', 'stage_planner.ros.planner_node', '--ros-args'] + args
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=os.environ.copy())


BAD_NODE_ARGS = [
    (['-p', 'robot:=robot7'], "parameter robot: unknown robot 'robot7'"),
    (['-p', 'robot:=robot1', '-p', 'policy:=/no/such/policy.pt'], 'parameter policy: no such checkpoint'),
    (['-p', 'robot:=robot1', '-p', 'timing:=sometimes'], 'parameter timing'),
    (['-p', 'robot:=robot1', '-p', 'nav_timeout_s:=-3.0'], 'parameter nav_timeout_s'),
    (['-p', 'robot:=robot1', '-p', 'map:=no_such_map'], 'parameter map'),
    (['-p', 'robot:=robot1', '-p', 'goal_backend:=carrier_pigeon'], 'parameter goal_backend'),
    (['-p', 'robot:=robot1', '-p', 'bogus_param:=1'], 'parameter bogus_param: unknown parameter'),
    (['-p', 'robot:=robot1', '-p', 'teammate_timeout:=5.0'], 'did you mean teammate_timeout_s?'),
    (['-p', 'robot:=robot1', '-p', 'nav_timeout_s:=20'], 'parameter nav_timeout_s: must be a double'),
    (['-p', 'robot:=robot1', '-p', 'num_robots:=-1'], 'parameter num_robots: must be >= 0'),
]


@pytest.mark.ros
@pytest.mark.parametrize('args,needle', first_case_fast(BAD_NODE_ARGS))
def test_node_exits_with_one_line(ros_env, args, needle):
    r = run_node(args)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith('stage-planner:'), r.stderr
    assert 'Traceback' not in r.stderr + r.stdout


@pytest.mark.ros
@pytest.mark.parametrize('args,needle', BAD_NODE_ARGS)
def test_node_main_in_process_exits_with_one_line(ros_env, call_main, args, needle):
    """The same cases through ``planner_node.main`` in this process (what the console script runs)."""
    from stage_planner.ros import planner_node
    code, out, err = call_main(planner_node.main, ['stage-planner', '--ros-args'] + args)
    lines = [l for l in err.splitlines() if l.strip()]
    assert code == 2, err
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith('stage-planner:'), err
    assert 'Traceback' not in err + out


def test_resume_record_rules(tmp_path):
    """A saved record is used only if recent and of a running mission (a finished one starts fresh)."""
    import json
    from stage_planner.ros.planner_node import read_resume
    f = tmp_path / 'r.json'
    assert read_resume(str(f), 600.0, 1000.0) is None                     # missing
    f.write_text('{broken')
    assert read_resume(str(f), 600.0, 1000.0) is None                     # corrupt
    f.write_text(json.dumps({'saved': 900.0, 'phase': 'waiting', 'step': 3}))
    assert read_resume(str(f), 600.0, 1000.0)['step'] == 3
    assert read_resume(str(f), 50.0, 1000.0) is None                      # too old
    f.write_text(json.dumps({'saved': 900.0, 'phase': 'holding', 'step': 3}))
    assert read_resume(str(f), 600.0, 1000.0) is None                     # mission over


@pytest.mark.ros
@pytest.mark.slow
def test_navigate_to_pose_without_nav2_is_one_line(ros_env):
    try:
        import nav2_msgs  # noqa: F401
        pytest.skip('nav2_msgs installed: the backend would start')
    except ImportError:
        pass
    r = run_node(['-p', 'robot:=robot1', '-p', 'goal_backend:=navigate_to_pose'])
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and len(lines) == 1 and 'needs nav2_msgs' in lines[0], r.stderr


@pytest.mark.ros
def test_navigate_to_pose_without_nav2_is_one_line_in_process(ros_env, call_main):
    try:
        import nav2_msgs  # noqa: F401
        pytest.skip('nav2_msgs installed: the backend would start')
    except ImportError:
        pass
    from stage_planner.ros import planner_node
    code, out, err = call_main(planner_node.main, ['stage-planner', '--ros-args', '-p', 'robot:=robot1',
                                                   '-p', 'goal_backend:=navigate_to_pose'])
    lines = [l for l in err.splitlines() if l.strip()]
    assert code == 2 and len(lines) == 1 and 'needs nav2_msgs' in lines[0], err
