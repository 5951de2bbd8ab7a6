"""Every command that takes a map takes the same scenario overrides (the loader's argument group),
and stage-bringup hands them to every node it starts, which applies them the same way."""
import argparse
import ast
import os

import pytest

from topo_map.loader import ScenarioOverrides, add_override_args, load_map, override_params, overrides_from_params

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FLAGS = ('--passable-prob', '--num-robots', '--horizon')


def _topo_map_subparsers():
    from topo_map import cli
    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def map_parsers():
    """console script (or topo-map sub-command) -> its parser, for every one that reads or writes a map."""
    from stage_planner.bringup import mission
    from stage_planner.cli import distill, eval as eval_cli, exact, rollout, train
    from topo_map import report_edge
    out = {f'topo-map {name}': p for name, p in _topo_map_subparsers().items()}
    out.update({'stage-train': train.build_parser(), 'stage-distill': distill.build_parser(),
                'stage-eval': eval_cli.build_parser(),
                'stage-exact': exact.build_parser(), 'stage-rollout': rollout.build_parser(),
                'stage-bringup': mission.build_parser(), 'stage-report-edge': report_edge.build_parser()})
    return out


# console scripts without map flags: ROS nodes (their map and overrides are ROS parameters, checked
# below) and the lab demo (always the lab map)
NO_MAP_FLAGS = {'topo-map-server', 'stage-planner', 'stage-lab-demo', 'sim-bridge', 'mission-watch', 'stage-lifecycle',
                'stage-replay-view'}


def _console_scripts():
    names = set()
    for setup in ('ros2_ws/src/topo_map/setup.py', 'ros2_ws/src/stage_planner/setup.py', 'sim_bridge/setup.py'):
        path = os.path.join(ROOT, setup)
        if not os.path.isfile(path):
            continue
        for node in ast.walk(ast.parse(open(path).read())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and ' = ' in node.value \
                    and ':' in node.value:
                names.add(node.value.split(' = ')[0].strip())
    return names


def _signature(action):
    return (tuple(action.option_strings), action.type, action.default, action.metavar, action.help)


def test_every_map_cli_has_the_shared_override_group():
    ref = argparse.ArgumentParser()
    add_override_args(ref)
    want = sorted(_signature(a) for a in ref._actions if a.option_strings and a.option_strings[0] in FLAGS)
    parsers = map_parsers()
    assert _console_scripts() - NO_MAP_FLAGS <= {k.split()[0] for k in parsers}
    for name, p in parsers.items():
        group = [g for g in p._action_groups if g.title == 'scenario overrides']
        assert len(group) == 1, f'{name} has no scenario overrides group'
        got = sorted(_signature(a) for a in group[0]._group_actions)
        assert got == want, name


def test_bringup_passes_the_overrides_to_every_node():
    from stage_planner.bringup import mission
    from stage_planner.bringup.nodes_spec import node_list
    a = mission.parse_args(['--map', 'simple_case', '--passable-prob', '0.3', '--num-robots', '3', '--horizon', '12'])
    assert mission.check_args(a) is None
    specs = node_list(mission.config_from_args(a, '/tmp/x'))
    assert [s.name for s in specs].count('stage_planner') == 3
    for s in specs:
        assert {k: s.params[k] for k in ('passable_prob', 'num_robots', 'horizon')} == \
            {'passable_prob': 0.3, 'num_robots': 3, 'horizon': 12}, s.label
    # and without flags every node keeps the map's own scenario
    for s in node_list(mission.config_from_args(mission.parse_args([]), '/tmp/x')):
        assert overrides_from_params(s.params['passable_prob'], s.params['num_robots'],
                                     s.params['horizon']) == ScenarioOverrides(), s.label


@pytest.mark.parametrize('argv,needle', [
    (['--passable-prob', '2'], '--passable-prob: must be in [0, 1], got 2.0'),
    (['--horizon', '0'], '--horizon: must be an integer >= 1, got 0'),
    (['--num-robots', 'two'], "argument --num-robots: invalid int value: 'two'"),
])
def test_bringup_bad_override_is_one_line_exit_2(argv, needle, capsys):
    from stage_planner.bringup import cli
    try:
        rc = cli.main(argv)
    except SystemExit as e:      # argparse's own errors
        rc = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and needle in err[0] and err[0].startswith('stage-bringup: error:'), err


def test_nodes_apply_the_overrides_like_the_clis():
    from stage_planner.runtime.parameters import PlannerConfig
    from stage_planner.runtime.planner_config import load_map_for
    from topo_map.map_server_node import MapServerConfig
    ov = ScenarioOverrides(passable_prob=0.3, num_robots=3, horizon=12)
    want = load_map('simple_case', ov).content_hash()
    params = override_params(ov)
    assert load_map_for(PlannerConfig(robot='robot3', map='simple_case', **params)).content_hash() == want
    assert MapServerConfig(map='simple_case', **params).validate().overrides() == ov
    from sim_bridge.sim_core import ScenarioError, SimConfig, validate_config
    assert overrides_from_params(*(getattr(validate_config(SimConfig(**params)), k)
                                   for k in ('passable_prob', 'num_robots', 'horizon'))) == ov
    with pytest.raises(ScenarioError, match='passable_prob'):
        validate_config(SimConfig(passable_prob=1.5))


def test_topo_map_import_rmf_applies_the_overrides(tmp_path, capsys):
    import yaml
    from topo_map import cli
    from topo_map.rmf import to_rmf
    rmf = tmp_path / 'nav.yaml'
    rmf.write_text(yaml.safe_dump(to_rmf(load_map('simple_case'))))
    out = tmp_path / 'map.yaml'
    assert cli.main(['import-rmf', str(rmf), '--out', str(out), '--passable-prob', '0.3', '--horizon', '12']) == 0
    m = load_map(str(out))
    assert set(m.vulnerable.values()) == {0.3} and m.scenario.horizon == 12


@pytest.mark.parametrize('ov', [ScenarioOverrides(), ScenarioOverrides(0.8, None, 30), ScenarioOverrides(None, 4, None),
                                ScenarioOverrides(0.0, 2, 12)])
def test_override_flags_parse_back_to_the_same_overrides(ov):
    """What a tool passes on to another (override_flags) is read back by the shared argument group as
    the same overrides: nothing is lost or added on the way."""
    from topo_map.loader import override_flags, overrides_from_args
    ap = argparse.ArgumentParser()
    add_override_args(ap)
    flags = override_flags(ov)
    assert overrides_from_args(ap.parse_args(flags)) == ov
    assert len(flags) == 2 * sum(v is not None for v in (ov.passable_prob, ov.num_robots, ov.horizon))
