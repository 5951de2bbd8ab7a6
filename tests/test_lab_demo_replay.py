"""The lab-demo replay: one trained policy through the full ROS stack (the default mode: one
process per mission hosting every node, over DDS), both edge statuses, paths equal to the
pure-environment rollout; bad CLI input gets one line and exit 2. The one-process-per-node layout
(``--separate-processes``) is the plain ``stage-bringup`` of tests/test_integration_ros.py."""
import os
import subprocess
import sys

import pytest

from stage_planner.demo import lab_demo

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
POLICY = os.path.join(ROOT, 'policies', 'lab_demo', 'seed0.pt')


@pytest.mark.ros
@pytest.mark.slow
def test_replay_one_policy_both_statuses_matches_pure_env(ros_env, tmp_path):
    cfg = lab_demo.ReplayConfig(policies=(POLICY,), out=str(tmp_path / 'out'), jobs=2, time_scale=40.0,
                                timeout=90.0, domain_base=int(ros_env['ROS_DOMAIN_ID'])).validate()
    assert not cfg.separate_processes      # the default: what ./run_demo.sh runs
    results = [lab_demo.run_case(lab_demo.Case(POLICY, ok, 16), cfg, int(ros_env['ROS_DOMAIN_ID']))
               for ok in (True, False)]
    by = {r.edge: r for r in results}
    for r in results:
        assert r.state == 'captured', r
        assert r.matches_env, (r.robot1_path, r.robot2_path)
        assert r.robot2_path[-1] == 16 or r.robot1_path[-1] == 16
        assert os.path.isfile(os.path.join(cfg.out, r.bag, 'metadata.yaml'))
        with open(os.path.join(cfg.out, 'runs', r.case, 'bringup.log')) as f:
            assert 'nodes in one process' in f.read()
    # the route adapts to what robot 1 revealed at node 8
    assert by['passable'].robot2_used_edge and 8 in by['passable'].robot2_path
    assert not by['blocked'].robot2_used_edge and 8 not in by['blocked'].robot2_path
    assert by['passable'].capture_time < by['blocked'].capture_time


def test_used_edge_and_adapts_rules():
    assert lab_demo.used_edge([4, 3, 2, 8, 15, 16]) and lab_demo.used_edge([16, 15, 8])
    assert not lab_demo.used_edge([1, 8, 9, 15])
    mk = lambda edge, target, p2: lab_demo.CaseResult('c', 'p', edge, target, 0.25, robot2_path=p2)  # noqa: E731
    assert lab_demo.adapts([mk('passable', 16, [4, 3, 2, 8, 15, 16]), mk('blocked', 16, [4, 3, 5, 6, 7])])
    assert not lab_demo.adapts([mk('passable', 16, [4, 3, 5]), mk('blocked', 16, [4, 3, 5, 6, 7])])
    assert not lab_demo.adapts([mk('passable', 16, [4, 3, 2, 8, 15, 16]), mk('blocked', 16, [4, 3, 2, 8])])


def test_separate_processes_flag():
    assert not lab_demo.parse_args(['--policies', 'baseline:optimistic']).separate_processes
    assert lab_demo.parse_args(['--policies', 'baseline:optimistic', '--separate-processes']).separate_processes


def test_case_weights_sum_to_one():
    assert sum(c.weight for c in lab_demo.cases(['x'])) == pytest.approx(1.0)


@pytest.mark.parametrize('args, expected', [
    (['--policies', '/nonexistent/seed0.pt'], "--policies: no such checkpoint '/nonexistent/seed0.pt'"),
    (['--policies', 'baseline:optimistic', '--jobs', '0'], '--jobs must be >= 1'),
    (['--policies', 'baseline:optimistic', '--time-scale', '-1'], '--time-scale must be > 0'),
    (['--policies', 'baseline:optimistic', '--domain-base', '231', '--jobs', '3'], 'must lie in 0..232'),
    (['--jobs', 'many'], "invalid int value: 'many'"),
])
def test_bad_flags_one_line_exit_2(args, expected, tmp_path):
    p = subprocess.run([sys.executable, '-m', 'stage_planner.demo.lab_demo', '--out', str(tmp_path / 'o'), *args],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], p.stderr
    assert not (tmp_path / 'o').exists()   # nothing written
