"""scripts/fault_suite.py: its bad flags and its report (the missions themselves are what it measures:
results/reliability/)."""
import argparse
import json
import os

import pytest

from in_process import load_script, main_in_process


@pytest.mark.parametrize('args,needle', [
    (['--missions', '0'], '--missions must be >= 1'),
    (['--domain-base', '200'], '--domain-base must lie in 0..172'),
    (['--missions', 'many'], "invalid int value: 'many'"),
    (['--map', 'no_such_map'], "no_such_map: file: no such file, and not a shipped map"),
    (['--map', 'office'], "trained for map 'simple_case'"),             # the default policy on another map
    (['--policy', 'baseline:bogus'], 'bogus'),
    (['--passable-prob', '1.5'], '--passable-prob: must be in [0, 1], got 1.5'),
])
def test_bad_flags_exit_2(args, needle, tmp_path):
    r = main_in_process(load_script('fault_suite').main, args + ['--out', str(tmp_path / 'o'),
                                                                 '--report', str(tmp_path / 'r.md')])
    assert r.returncode == 2 and needle in r.stderr
    assert not (tmp_path / 'o').exists() and not (tmp_path / 'r.md').exists()


def test_report_counts_and_lists_the_failures(tmp_path):
    fs = load_script('fault_suite')
    base = dict(scenario='simple_blocked.yaml', summary='stage-bringup: mission captured', equals_pure_env=True,
                log_complete=True, bag_readable=True, false_reports=0, wall_s=1.0)
    recs = [dict(base, mission=0, fault='none', exit=0, passed=True),
            dict(base, mission=1, fault='sim_kill', exit=1, equals_pure_env=False, passed=True),
            dict(base, mission=2, fault='forged', exit=0, equals_pure_env=False, passed=False)]
    args = argparse.Namespace(missions=3, out=str(tmp_path), report=str(tmp_path / 'r.md'))
    fs.write_report(recs, args, 60.0, fs.Setup(fs.DEFAULT_MAP, fs.POLICY))
    md = (tmp_path / 'r.md').read_text()
    assert (tmp_path / 'r.json').is_file()
    assert '**2 of 3 passed**' in md and '| forged | 1 | 0 | 0 | 1 | 1 | 0 |' in md
    assert '- m002 forged (simple_blocked.yaml): exit 0' in md and 'unreadable bags: 0' in md
    assert 'Command: `python scripts/fault_suite.py --missions 3`' in md
    assert 'map simple_case, 2 robots (robot1, robot2), policy policies/simple_case/p05.pt, the scenario files' in md


def test_another_map_draws_each_mission_from_its_priors(tmp_path):
    """A map other than simple_case: mission i is episode seed i, the overrides go to stage-bringup,
    the faults name that map's robots and edges, and the report gives the whole command."""
    fs = load_script('fault_suite')
    from topo_map.loader import ScenarioOverrides
    setup = fs.Setup('office', 'baseline:optimistic', ScenarioOverrides(num_robots=3))
    cmd = setup.bringup_cmd(4, str(tmp_path / 'o'), 'm')
    assert cmd[cmd.index('--seed') + 1] == '4' and '--scenario' not in cmd
    assert cmd[cmd.index('--num-robots') + 1] == '3' and cmd[cmd.index('--map') + 1] == 'office'
    assert setup.robots == ['robot1', 'robot2', 'robot3'] and tuple(sorted(setup.edge)) in setup.topo.vulnerable
    xy = setup.topo.positions()
    assert setup.far[0] > xy[:, 0].max() + 1 and setup.far[1] > xy[:, 1].max() + 1
    seq = setup.pure_sequence(4)
    assert len(seq[0]) == 3 and seq[0] == [setup.topo.node_ids[v] for v in setup.topo.robot_start_indices()]
    assert setup.label(4) == 'seed 4'
    args = argparse.Namespace(missions=8, out=str(tmp_path), report=str(tmp_path / 'r.md'))
    fs.write_report([], args, 1.0, setup)
    md = (tmp_path / 'r.md').read_text()
    assert 'Command: `python scripts/fault_suite.py --map office --policy baseline:optimistic --num-robots 3 ' \
           '--missions 8`' in md and 'drawn from the map\'s priors' in md


def test_records_of_another_setup_are_refused(tmp_path):
    runs = tmp_path / 'o' / 'runs'
    runs.mkdir(parents=True)
    (runs / 'm000.json').write_text(json.dumps({'mission': 0, 'fault': 'none'}))   # a default-setup record
    r = main_in_process(load_script('fault_suite').main,
                        ['--map', 'office', '--policy', 'baseline:optimistic', '--out', str(tmp_path / 'o'),
                         '--report', str(tmp_path / 'r.md')])
    assert r.returncode == 2
    assert 'm000.json is a mission of map simple_case, policy policies/simple_case/p05.pt, not of map office, ' \
           'policy baseline:optimistic: choose another --out' in r.stderr
    assert os.listdir(runs) == ['m000.json'] and not (tmp_path / 'r.md').exists()
