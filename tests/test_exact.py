"""Exact planner: hand-computed tiny graphs, the simple_case reference bound, policy replay, CLI."""
import json
import subprocess
import sys

import numpy as np
import pytest

from topo_map.loader import ScenarioOverrides, load_map, map_from_dict
from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
from stage_planner.core.evaluate import evaluate
from stage_planner.planners.exact import ExactError, ExactPlanner, ExactPolicy
from stage_planner.cli.exact import main


def tiny_map(edges, vulnerable=(), robots=(1,), prior=None, horizon=20, motion='stationary'):
    n = max(max(e) for e in edges)
    doc = {'format': 'stage_topo_map', 'version': 1, 'name': 'tiny', 'frame_id': 'map',
           'nodes': [{'id': i + 1, 'x': 2.0 * i, 'y': 0.0} for i in range(n)],
           'edges': [list(e) for e in edges],
           'vulnerable_edges': [{'edge': list(e), 'p': p} for e, p in vulnerable],
           'scenario': {'robots': [{'name': f'r{k}', 'start': s} for k, s in enumerate(robots)],
                        'target_prior': prior, 'target_motion': {'model': motion}, 'horizon': horizon}}
    return map_from_dict(doc)


def test_path_of_three():
    # robot at 1, target at 2 or 3 (1/2 each): go 2 (t=1) then 3 (t=2): 0.5*1 + 0.5*2
    topo = tiny_map([(1, 2), (2, 3)], prior={2: 0.5, 3: 0.5})
    assert ExactPlanner(topo).optimal_mean_capture_time() == pytest.approx(1.5)


@pytest.mark.parametrize('horizon, want', [(20, 2.9), (3, 2.3)])
def test_path_of_four_both_directions(horizon, want):
    # robot at 2, prior 1: 0.3, 4: 0.7. Left first: 0.3*1 + 0.7*4 = 3.1; right first: 0.7*2 + 0.3*5 = 2.9.
    # With T = 3 (uncaptured counts 3): left 0.3*1 + 0.7*3 = 2.4; right 0.7*2 + 0.3*3 = 2.3.
    topo = tiny_map([(1, 2), (2, 3), (3, 4)], robots=(2,), prior={1: 0.3, 4: 0.7}, horizon=horizon)
    assert ExactPlanner(topo).optimal_mean_capture_time() == pytest.approx(want)


def test_target_on_start_counts_zero():
    topo = tiny_map([(1, 2), (2, 3)], prior={1: 0.5, 3: 0.5})
    assert ExactPlanner(topo).optimal_mean_capture_time() == pytest.approx(0.5 * 0 + 0.5 * 2)


def _detour_map(p):
    # safe path 1-2-3-4-5 (target at 5: 4 moves); or 1 -> 6 to see the vulnerable shortcut (6,5):
    # passable: 2 moves; blocked: back to 1 and the safe path: 2 + 4 = 6. E_risky = 2p + 6(1-p) = 6 - 4p.
    return tiny_map([(1, 2), (2, 3), (3, 4), (4, 5), (1, 6), (6, 5)], vulnerable=[((6, 5), p)],
                    prior={5: 1.0})


@pytest.mark.parametrize('p, want, first', [(0.3, 4.0, 2), (0.7, 6 - 4 * 0.7, 6), (0.9, 6 - 4 * 0.9, 6)])
def test_one_vulnerable_edge_detour(p, want, first):
    topo = _detour_map(p)
    planner = ExactPlanner(topo)
    assert planner.optimal_mean_capture_time() == pytest.approx(want)
    env = SearchEnv(topo, EnvConfig(batch_size=1))
    obs = env.reset()
    a = ExactPolicy(topo, planner=planner).act(obs, None)
    assert obs.action_nodes[0, 0, a[0, 0]] == topo.index(first)


def test_two_robots_split():
    # robots at 2 on path 1-2-3: prior 1: 0.5, 3: 0.5 -> one goes each way, capture at t = 1
    topo = tiny_map([(1, 2), (2, 3)], robots=(2, 2), prior={1: 0.5, 3: 0.5})
    assert ExactPlanner(topo).optimal_mean_capture_time() == pytest.approx(1.0)


@pytest.mark.parametrize('p', [0.3, 0.5, 0.7])
def test_simple_case_at_most_reference_strategy(p):
    """Reference strategy: 6.2 - 2.4p. The optimum found: robot1 1-6-7, robot2 the long way via 8;
    if the target is not at 7, robot1 returns 7-6-3 (t=4) and takes 3-16-17 (t=6) when passable,
    else robot2 arrives at t=11: 0.6*2 + 0.4*(6p + 11(1-p)) = 5.6 - 2p."""
    topo = load_map('simple_case', ScenarioOverrides(passable_prob=p))
    v = ExactPlanner(topo).optimal_mean_capture_time()
    assert v <= 6.2 - 2.4 * p + 1e-9
    assert v == pytest.approx(5.6 - 2 * p)


def test_exact_policy_replays_to_its_value():
    topo = load_map('simple_case', ScenarioOverrides(passable_prob=0.5))
    pol = ExactPolicy(topo)
    # every (edge, target) combination deterministically: passable/17 -> 6, blocked/17 -> 11, 7 -> 2
    for passable, target, want in ((True, 17, 6), (False, 17, 11), (True, 7, 2), (False, 7, 2)):
        env = SearchEnv(topo, EnvConfig(batch_size=1))
        kw = {'passable' if passable else 'blocked': [(3, 16)]}
        obs = env.reset(Scenario.from_ids(topo, target=target, **kw))
        while not env.done.all():
            obs, *_ = env.step(pol.act(obs, None))
        assert env.capture_time[0] == want
    r = evaluate(topo, pol, episodes=1000, seed=0, batch=500)
    assert abs(r.mean_capture_time - 4.6) < max(r.ci95, 0.05) * 1.5


def test_lab_demo_runs():
    topo = load_map('lab_demo', ScenarioOverrides(passable_prob=0.5))
    v = ExactPlanner(topo).optimal_mean_capture_time()
    assert 0 < v < topo.scenario.horizon


def test_refuses_moving_target():
    with pytest.raises(ExactError, match='stationary targets only'):
        ExactPlanner(load_map('office'))


def test_state_limit():
    with pytest.raises(ExactError, match='too large'):
        ExactPlanner(load_map('simple_case'), max_states=10).optimal_mean_capture_time()


# ----------------------------------------------------------------------------- CLI
def test_cli_json(capsys):
    assert main(['--map', 'simple_case', '--passable-prob', '0.3', '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d) >= {'map', 'passable_prob', 'optimal_mean_capture_time', 'states_evaluated', 'seconds'}
    assert d['map'] == 'simple_case' and d['passable_prob'] == 0.3
    assert d['optimal_mean_capture_time'] == pytest.approx(5.0) and d['states_evaluated'] > 0


@pytest.mark.parametrize('argv, needle', [
    (['--map', 'office'], 'stationary targets only'),
    (['--map', 'no_such_map'], 'not a shipped map'),
    (['--map', 'simple_case', '--passable-prob', '1.5'], '--passable-prob'),
    (['--map', 'simple_case', '--max-states', '0'], '--max-states'),
    (['--map', 'simple_case', '--max-states', '5'], 'too large'),
    ([], 'required'),
    (['--map', 'simple_case', '--bogus'], 'unrecognized'),
])
def test_cli_bad_input_one_line_exit_2(capsys, argv, needle):
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count('\n') == 1 and 'Traceback' not in err


def test_cli_subprocess_no_traceback():
    r = subprocess.run([sys.executable, '-m', 'stage_planner.cli.exact', '--map', 'museum'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count('\n') == 1 and 'Traceback' not in r.stderr


def test_first_actions_simple_case():
    topo = load_map('simple_case')
    fa = ExactPlanner(topo).first_actions()
    assert len(fa) == 1 and fa[0][0] == 1.0                       # nothing is revealed at t = 0
    assert [topo.node_ids[v] for v in fa[0][2]] == [6, 5]         # robot1 1 -> 6, robot2 2 -> 5
