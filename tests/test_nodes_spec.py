"""node_list(): the one node list of bringup and the launch files (launch itself is not imported)."""
import importlib.util
import os
import sys
import time

import pytest
import yaml

from stage_planner.bringup import cli, supervisor as bringup
from stage_planner.bringup.nodes_spec import BringupConfig, command, node_list, params_yaml

LAUNCH = os.path.join(os.path.dirname(__file__), '..', 'ros2_ws', 'src', 'stage_planner', 'launch')


def load_launch(name):
    spec = importlib.util.spec_from_file_location(name.replace('.', '_'), os.path.join(LAUNCH, name))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_default_node_list():
    specs = node_list(BringupConfig(time_scale=20.0, out_dir='/tmp/x'))
    assert [(s.module, s.namespace) for s in specs] == [
        ('topo_map.map_server_node', ''), ('stage_planner.ros.planner_node', '/robot1'),
        ('stage_planner.ros.planner_node', '/robot2'), ('sim_bridge.sim_node', '')]
    p1 = specs[1].params
    assert p1['robot'] == 'robot1' and p1['policy'] == 'baseline:optimistic' and p1['timing'] == 'lockstep'
    # the sim clock: timeouts stay planner.yaml's (simulated seconds), max_speed is in simulated m/s
    assert 'nav_timeout_s' not in p1 and 'teammate_timeout_s' not in p1
    assert p1['max_speed'] == 2.0 and all(s.params['use_sim_time'] is True for s in specs[:3])
    assert 'use_sim_time' not in specs[3].params       # the sim is the clock
    assert p1['state_file'] == '/tmp/x/state/robot1.json'
    assert specs[3].params['time_scale'] == 20.0 and specs[3].params['out_dir'] == '/tmp/x'
    assert all(s.executable in ('topo-map-server', 'stage-planner', 'sim-bridge') for s in specs)


def test_num_robots_override_and_extra_params():
    specs = node_list(BringupConfig(map='office', num_robots=4, with_map_server=False,
                                    planner_params=(('nav_timeout_s', 3.0),)))
    planners = [s for s in specs if s.module == 'stage_planner.ros.planner_node']
    assert len(planners) == 4 and all(s.params['nav_timeout_s'] == 3.0 and s.params['num_robots'] == 4
                                      for s in planners)
    assert len({s.namespace for s in planners}) == 4


def test_sim_launch_file_equals_node_list():
    mod = load_launch('stage_sim.launch.py')
    args = {'map': 'simple_case', 'policy': 'baseline:conservative', 'time_scale': '20', 'out_dir': '/tmp/o',
            'scenario': 'scn.yaml', 'seed': '4'}
    assert mod.node_specs(args) == node_list(BringupConfig(
        map='simple_case', policy='baseline:conservative', time_scale=20.0, out_dir='/tmp/o', scenario='scn.yaml',
        seed=4))
    assert mod.node_specs({}) == node_list(BringupConfig())


def test_robot_launch_file_is_one_planner():
    mod = load_launch('stage_robot.launch.py')
    specs = mod.node_specs({'robot': 'robot2', 'map': 'simple_case'})
    assert specs == node_list(BringupConfig(robots=('robot2',), with_sim=False, with_map_server=False))
    assert 'use_sim_time' not in specs[0].params and 'max_speed' not in specs[0].params   # a real robot: wall clock
    assert [(s.module, s.namespace) for s in specs] == [('stage_planner.ros.planner_node', '/robot2')]


def test_launch_file_never_imports_launch_at_module_level():
    for name in ('stage_sim.launch.py', 'stage_robot.launch.py'):
        src = open(os.path.join(LAUNCH, name)).read()
        top = [l for l in src.splitlines() if l.startswith(('import ', 'from '))]
        assert top and not any('launch' in l.split()[1] for l in top), top


def test_params_yaml_and_command():
    s = node_list(BringupConfig())[1]
    doc = yaml.safe_load(params_yaml(s))
    assert doc['/**']['ros__parameters'] == s.params
    cmd = command(s, '/p.yaml', 'py')
    assert cmd == ['py', '-m', 'stage_msgs_py.node_runner', 'stage_planner.ros.planner_node', '--ros-args', '-r', '__node:=stage_planner',
                   '-r', '__ns:=/robot1', '--params-file', '/p.yaml']


BAD_SCENARIOS = {'field': 'bogus: 1\n', 'yaml': 'edges: [\n', 'edge': 'edges: [{edge: [1, 2], passable: false}]\n'}


@pytest.mark.parametrize('what,needle', [('field', 'unknown scenario field(s) bogus'), ('yaml', 'not valid YAML'),
                                         ('edge', '[1, 2] is not an edge of map simple_case')])
def test_bringup_bad_scenario_content_exit_2_nothing_written(tmp_path, capsys, what, needle):
    """A scenario the sim would refuse is a bad argument: refused before any node starts."""
    scn = tmp_path / 'scn.yaml'
    scn.write_text(BAD_SCENARIOS[what])
    out = tmp_path / 'out'
    assert cli.main(['--scenario', str(scn), '--out', str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('stage-bringup: error: --scenario: ') and needle in err[0], err
    assert not out.exists()


@pytest.mark.parametrize('argv,needle', [
    (['--time-scale', '0'], '--time-scale'),
    (['--timeout', '-1'], '--timeout'),
    (['--scenario', '/nonexistent.yaml'], '--scenario'),
    (['--policy', '/nonexistent.pt'], '--policy'),
    (['--map', 'no_such_map'], '--map'),
    (['--num-robots', '-2'], '--num-robots'),
    (['--restarts', '-1'], '--restarts must be >= 0, got -1'),
    (['--restarts', 'many'], "argument --restarts: invalid int value: 'many'"),
    (['--restarts', '1', '--in-process'], '--restarts: not with --in-process'),
])
def test_bringup_bad_arguments_one_line(capsys, argv, needle):
    try:
        code = cli.main(argv)
    except SystemExit as e:    # argparse's own errors (a value of the wrong type)
        code = e.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and err[0].startswith('stage-bringup: error:')


TRAINED = os.path.join(os.path.dirname(__file__), '..', 'policies', 'simple_case', 'p05.pt')


@pytest.mark.parametrize('what,needle', [
    ('empty', 'empty file (0 bytes)'),
    ('garbage', 'not a PyTorch checkpoint'),
    pytest.param('other_map', 'trained for map', marks=pytest.mark.skipif(not os.path.isfile(TRAINED),
                                                                          reason='no trained simple_case policy')),
])
def test_bringup_bad_checkpoint_exit_2_nothing_written(tmp_path, capsys, what, needle):
    """A checkpoint every planner would refuse is a bad argument: its one-line reason, before any node starts."""
    if what == 'other_map':
        argv = ['--map', 'office', '--policy', TRAINED]
    else:
        bad = tmp_path / 'bad.pt'
        bad.write_bytes(b'' if what == 'empty' else b'not a checkpoint')
        argv = ['--policy', str(bad)]
    out = tmp_path / 'out'
    assert cli.main(argv + ['--out', str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('stage-bringup: error: --policy: ') and needle in err[0], err
    assert 'Traceback' not in err[0] and 'weights_only' not in err[0]
    assert not out.exists()


def _fake_mission(monkeypatch, tmp_path, codes):
    """Patch the supervisor so that the planner robot1 and the sim are ``python -c`` stand-ins: each
    run of a stand-in counts itself in ``<label>.runs`` and exits with ``codes[label][run]`` (the
    last entry repeats; None = sleep until stopped). The mission watch is a module that does not exist
    (its exit is ignored), so the mission ends only by a child's exit."""
    from stage_planner.bringup.nodes_spec import MAP_SERVER_MODULE, PLANNER_MODULE, NodeSpec
    specs = [NodeSpec('stage_planner', 'stage_planner', 'stage-planner', PLANNER_MODULE, '/robot1', ()),
             NodeSpec('sim_bridge', 'sim_bridge', 'sim-bridge', 'sim_bridge.sim_node', '', ())]
    if 'map_server' in codes:   # the map server too, started first as bringup does
        specs.insert(0, NodeSpec('map_server', 'topo_map', 'topo-map-server', MAP_SERVER_MODULE, '', ()))
    monkeypatch.setattr(bringup, 'prepare', lambda cfg: [(s, '') for s in specs])
    monkeypatch.setattr(bringup, 'WATCH', NodeSpec('mission_watch', 'p', 'e', 'no_such_module_stage_watch', '', ()))

    def command(spec, pfile, python):
        counter = str(tmp_path / f'{spec.label.replace("/", "_")}.runs')
        code = ('import os, signal, sys, time\n'
                f'p, codes = {counter!r}, {codes[spec.label]!r}\n'
                'n = int(open(p).read()) if os.path.exists(p) else 0\n'
                'open(p, "w").write(str(n + 1))\n'
                'c = codes[min(n, len(codes) - 1)]\n'
                "print(\"planner for robot1 on map 'simple_case' (stand-in)\", flush=True)\n"
                'if c is None: time.sleep(60)\n'
                'elif c < 0: os.kill(os.getpid(), -c)\n'
                'sys.exit(c)\n')
        return [python, '-c', code]
    monkeypatch.setattr(bringup, 'command', command)

    def runs(label):
        return int((tmp_path / f'{label.replace("/", "_")}.runs').read_text())
    return BringupConfig(out_dir=str(tmp_path / 'out')), runs


def test_bringup_restarts_a_dead_planner_up_to_n_times(monkeypatch, tmp_path, capsys):
    """Killed or crashed planners come back with the same command line, each start logged; a
    planner out of restarts ends the mission."""
    from stage_planner.bringup.mission import summary
    cfg, runs = _fake_mission(monkeypatch, tmp_path, {'robot1/stage_planner': [-9, 1], 'sim_bridge': [None]})
    res = bringup.run(cfg, timeout=60, quiet=True, restarts=2)
    assert res['state'] == 'child_exited' and res['failed'] == 'robot1/stage_planner' and res['code'] == 1, res
    assert res['restarts'] == {'robot1/stage_planner': 2} and runs('robot1/stage_planner') == 3
    assert runs('sim_bridge') == 1 and res['exit'] == 1
    err = capsys.readouterr().err.splitlines()
    starts = [l.split('): ', 1)[1] for l in err if l.startswith('stage-bringup: start robot1/stage_planner (pid ')]
    assert len(starts) == 3 and len(set(starts)) == 1, err
    assert sum(l.startswith('stage-bringup: start sim_bridge (pid ') for l in err) == 1
    assert ('stage-bringup: robot1/stage_planner exited with signal SIGKILL before the end of the mission: '
            'restart 1 of 2') in err
    assert 'stage-bringup: robot1/stage_planner exited with code 1 before the end of the mission: restart 2 of 2' in err
    assert 'exited with code 1 after 2 restarts' in summary(res, cfg.out_dir)


def test_bringup_restarts_a_dead_map_server_and_the_planners_stay(monkeypatch, tmp_path, capsys):
    """The map server keeps no state the transient-local topics do not give back: killed, it is started
    again (the planners and the sim go on untouched), up to the same number of restarts."""
    cfg, runs = _fake_mission(monkeypatch, tmp_path, {'map_server': [-9, -9, 1], 'robot1/stage_planner': [None],
                                                      'sim_bridge': [None]})
    res = bringup.run(cfg, timeout=60, quiet=True, restarts=2)
    assert res['state'] == 'child_exited' and res['failed'] == 'map_server' and res['code'] == 1, res
    assert res['restarts'] == {'map_server': 2} and runs('map_server') == 3
    assert runs('robot1/stage_planner') == 1 and runs('sim_bridge') == 1
    assert ('stage-bringup: map_server exited with signal SIGKILL before the end of the mission: restart 1 of 2'
            in capsys.readouterr().err)


def test_sim_waits_for_every_planner_to_come_up():
    """The sim's clock must not run while a planner is still loading: bringup starts the sim once every
    planner child has logged its start-up line or exited (or the wait limit passed)."""
    from types import SimpleNamespace
    from stage_planner.bringup.nodes_spec import PLANNER_MODULE

    def child(label, running=True):
        return SimpleNamespace(spec=SimpleNamespace(module=PLANNER_MODULE, label=label),
                               proc=SimpleNamespace(poll=lambda: None if running else 1))
    kids = [child('robot1/stage_planner'), child('robot2/stage_planner'), child('robot3/stage_planner', running=False)]
    t0 = time.monotonic()
    bringup.wait_for_planners(kids, {'robot1/stage_planner', 'robot2/stage_planner'}, limit=5.0)
    assert time.monotonic() - t0 < 1.0                   # robot3 exited: nothing to wait for
    t0 = time.monotonic()
    bringup.wait_for_planners(kids, {'robot1/stage_planner'}, limit=0.5)
    assert time.monotonic() - t0 >= 0.5                  # robot2 neither ready nor exited: the whole limit


@pytest.mark.parametrize('codes,failed,code', [
    ({'robot1/stage_planner': [2], 'sim_bridge': [None]}, 'robot1/stage_planner', 2),   # refused its parameters
    ({'robot1/stage_planner': [0], 'sim_bridge': [None]}, 'robot1/stage_planner', 0),   # asked to stop
    ({'robot1/stage_planner': [None], 'sim_bridge': [-9]}, 'sim_bridge', -9),           # the sim is not restarted
])
def test_bringup_does_not_restart_what_cannot_resume(monkeypatch, tmp_path, capsys, codes, failed, code):
    cfg, runs = _fake_mission(monkeypatch, tmp_path, codes)
    res = bringup.run(cfg, timeout=60, quiet=True, restarts=3)
    assert res['state'] == 'child_exited' and res['failed'] == failed and res['code'] == code, res
    assert res['restarts'] == {} and runs(failed) == 1
    assert 'restart 1 of' not in capsys.readouterr().err


def test_stop_all_escalates_sigint_sigterm(tmp_path):
    """A child that ignores SIGINT is stopped by the SIGTERM that follows; one that handles SIGINT
    exits on it. Logs are streamed with the child's label."""
    import time
    from stage_planner.bringup.nodes_spec import NodeSpec
    stubborn = ("import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('up', flush=True); "
                "time.sleep(60)")
    polite = "import time; print('up', flush=True); time.sleep(60)"
    lines = []
    kids = [bringup.Child(NodeSpec(name, 'p', 'e', 'm', '', ()), [sys.executable, '-c', code],
                          str(tmp_path / f'{name}.log'), lambda c, l: lines.append((c.spec.label, l)))
            for name, code in (('stubborn', stubborn), ('polite', polite))]
    end = time.monotonic() + 20
    while len(lines) < 2 and time.monotonic() < end:
        time.sleep(0.05)
    t0 = time.monotonic()
    bringup.stop_all(kids, grace=1.0)
    assert ('polite', 'up') in lines and ('stubborn', 'up') in lines
    codes = {k.spec.name: k.proc.returncode for k in kids}
    assert codes['polite'] == -2 or codes['polite'] == 1        # KeyboardInterrupt traceback exits 1
    assert codes['stubborn'] == -15                              # SIGTERM
    assert time.monotonic() - t0 < 5.0


def test_stop_all_sends_sigterm_to_a_child_still_starting(tmp_path):
    """A child that has printed nothing yet (still importing) is not sent SIGINT, which would print a
    KeyboardInterrupt traceback into the mission's log, but SIGTERM: it ends at once and silently."""
    import time
    from stage_planner.bringup.nodes_spec import NodeSpec
    starting = "import time; time.sleep(60)"
    kid = bringup.Child(NodeSpec('starting', 'p', 'e', 'm', '', ()), [sys.executable, '-c', starting],
                        str(tmp_path / 'starting.log'), lambda c, l: None)
    time.sleep(0.5)
    t0 = time.monotonic()
    bringup.stop_all([kid], grace=3.0)
    assert kid.proc.returncode == -15 and time.monotonic() - t0 < 2.0
    assert 'Traceback' not in (tmp_path / 'starting.log').read_text()
