"""Rule-based baselines: plausible capture times, valid actions, planning graphs, determinism."""
import numpy as np
import pytest

from topo_map.loader import ScenarioOverrides, load_map
from stage_planner.planners.baselines import BASELINES, ConservativePlanner, OptimisticPlanner, assign_goals
from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
from stage_planner.core.evaluate import evaluate
from stage_planner.core.policy import Policy


def test_registry():
    assert set(BASELINES) == {'optimistic', 'conservative', 'random'}
    for make in BASELINES.values():
        pol = make()
        assert isinstance(pol, Policy) and pol.name in BASELINES


@pytest.mark.parametrize('name, lo, hi', [('optimistic', 4.3, 6.0), ('conservative', 4.3, 6.0),
                                          ('random', 8.0, 20.0)])
def test_simple_case_capture_time_plausible(name, lo, hi):
    """Exact optimum at p = 0.5 is 4.6; the reference two-option strategy gives 5.0."""
    topo = load_map('simple_case')
    r = evaluate(topo, BASELINES[name](), episodes=2000, seed=0, batch=500)
    assert np.isfinite(r.mean_capture_time) and lo < r.mean_capture_time < hi
    if name != 'random':
        assert r.capture_rate == 1.0


def _run_checking(topo, planner, dist_field, episodes=300, seed=3):
    """Every step: actions valid, and each robot with a goal moves one hop closer on the planner's graph."""
    env = SearchEnv(topo, EnvConfig(batch_size=episodes, seed=seed))
    obs = env.reset()
    steps = 0
    while not env.done.all():
        a = planner.act(obs, None)
        assert np.take_along_axis(obs.action_mask, a[..., None], axis=2).all()
        goals = planner.goals(obs)
        d = getattr(obs, dist_field)
        live = ~env.done
        nxt = np.take_along_axis(obs.action_nodes, a[..., None], axis=2)[..., 0]
        for b in np.flatnonzero(live):
            for i in range(obs.N):
                g, v = goals[b, i], obs.positions[b, i]
                if g >= 0 and g != v:
                    assert d[b, g, nxt[b, i]] == d[b, g, v] - 1
        obs, *_ = env.step(a)
        steps += 1
    return steps


def test_conservative_never_plans_through_unknown_edge():
    topo = load_map('office', ScenarioOverrides(passable_prob=0.5))
    planner = ConservativePlanner()
    assert _run_checking(topo, planner, 'dist') > 5
    # its planning distance is G_t only: it equals BFS over PASSABLE edges (unknown edges excluded)
    env = SearchEnv(topo, EnvConfig(batch_size=1, seed=0))
    obs = env.reset()
    from stage_planner.core.observation import hop_distances
    usable = obs.status[0] == 1
    assert np.array_equal(planner._dist(obs)[0], hop_distances(topo.num_nodes, topo.edge_index_pairs(), usable))


def test_optimistic_follows_optimistic_paths():
    topo = load_map('museum', ScenarioOverrides(passable_prob=0.5))
    assert _run_checking(topo, OptimisticPlanner(), 'dist_opt') > 5


def test_planners_differ_at_the_fork():
    """simple_case, (3,16) unknown: at t=0 robot2 (node 2) heads for 5 under both; at node 5 the
    optimistic robot assigned to 17 goes to 4 (towards 3-16), the conservative one to 8."""
    topo = load_map('simple_case')
    for planner, want in ((OptimisticPlanner(), 4), (ConservativePlanner(), 8)):
        env = SearchEnv(topo, EnvConfig(batch_size=1))
        obs = env.reset(Scenario.from_ids(topo, passable=[(3, 16)], target=17, robot_starts=[7, 5]))
        g = planner.goals(obs)
        assert g[0, 1] == topo.index(17)
        a = planner.act(obs, None)
        assert obs.action_nodes[0, 1, a[0, 1]] == topo.index(want)


def test_assign_goals_distinct():
    belief = np.array([[0.0, 0.5, 0.5, 0.0]])
    d = np.array([[[0, 1, 2, 3], [0, 1, 2, 3]]], dtype=float)
    g = assign_goals(belief, d)
    assert sorted(g[0]) == [1, 2]
    g = assign_goals(np.array([[0.0, 1.0, 0.0, 0.0]]), d)
    assert list(g[0]) == [1, 1]                  # only one node with mass: both go there
    g = assign_goals(np.array([[0.0, 1.0, 0.0, 0.0]]), np.array([[[0, 1, 2, 3], [np.inf] * 4]]))
    assert list(g[0]) == [1, -1]                 # nothing reachable: stay


def test_deterministic_given_obs():
    topo = load_map('office')
    env = SearchEnv(topo, EnvConfig(batch_size=8, seed=5))
    obs = env.reset()
    for make in (OptimisticPlanner, ConservativePlanner):
        a1 = make().act(obs, np.random.default_rng(0))
        a2 = make().act(obs, np.random.default_rng(1))
        assert np.array_equal(a1, a2)


def test_policy_helpers_respect_mask():
    from stage_planner.core.policy import masked_argmax, sample_masked
    logits = np.array([[5.0, 1.0, 0.0, 9.0]] * 4000)
    mask = np.array([[True, True, True, False]] * 4000)
    assert (masked_argmax(logits, mask) == 0).all()
    k = sample_masked(logits, mask, np.random.default_rng(0))
    assert not (k == 3).any()
    p = np.exp([5.0, 1.0, 0.0]) / np.exp([5.0, 1.0, 0.0]).sum()
    freq = np.bincount(k, minlength=4)[:3] / len(k)
    assert np.allclose(freq, p, atol=0.02)
    one = np.array([[False, False, True, False]])
    assert sample_masked(np.zeros((1, 4)), one, np.random.default_rng(1))[0] == 2
