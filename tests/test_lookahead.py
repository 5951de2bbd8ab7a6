"""SearchEnv.continue_from (planning by simulation from a team's knowledge) and the rollout
lookahead planner (stage_planner.planners.lookahead)."""
import numpy as np
import pytest

from topo_map.loader import ScenarioOverrides, load_map

from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
from stage_planner.core.rollout import enumerate_cases, run_cases, summarise
from stage_planner.planners.lookahead import RolloutLookahead, expected_remaining_time, graph_outcomes
from stage_planner.registry import resolve


@pytest.fixture(scope='module')
def simple():
    return load_map('simple_case')


def _mid_episode(topo, steps=2, B=6, seed=3):
    env = SearchEnv(topo, EnvConfig(batch_size=B, seed=seed))
    obs = env.reset()
    base = resolve('baseline:optimistic', topo)
    for _ in range(steps):
        obs, _, _, _ = env.step(base.act(obs, np.random.default_rng(0)))
    return env, obs, base


def test_continuation_copies_the_knowledge_and_draws_only_unknown_edges(simple):
    env, obs, _ = _mid_episode(simple)
    k, s = env.knowledge, env.static
    rows = np.array([0, 0, 3, 5])
    for u0, want in ((0.0, True), (1.0, False)):   # u < prior: passable
        sim = SearchEnv(simple, EnvConfig(batch_size=4, expected_capture=True))
        o = sim.continue_from(k, rows, np.full((4, s.E), u0))
        for name in ('status', 'positions', 'belief', 't', 'dist', 'dist_opt'):
            np.testing.assert_array_equal(getattr(o, name), getattr(obs, name)[rows])
        known = k.status[rows] != 0
        unknown = (k.status[rows] == 0) & s.vulnerable[None]
        np.testing.assert_array_equal(sim.truth[known], (k.status[rows] == 1)[known])
        assert (sim.truth[unknown] == want).all()
        assert (sim.truth[:, ~s.vulnerable]).all()
        np.testing.assert_array_equal(sim.true_belief, k.belief[rows])


def test_continuation_from_the_start_is_the_base_policys_exact_expected_capture_time(simple):
    # stationary target: the continuation integrates the target exactly, and one row per status of
    # the vulnerable edges weighted by its prior gives the policy's exact expected capture time
    base = resolve('baseline:optimistic', simple)
    cases = enumerate_cases(simple)
    exact = summarise(cases, run_cases(simple, base, cases)).mean_capture_time
    env = SearchEnv(simple, EnvConfig(batch_size=1, seed=0))
    obs = env.reset()
    s = env.static
    vul = np.flatnonzero(s.vulnerable)
    combos = np.array(np.meshgrid(*[[0.0, 1.0]] * len(vul))).reshape(len(vul), -1).T   # [C, V]
    u = np.full((len(combos), s.E), 0.5)
    u[:, vul] = combos
    w = np.prod(np.where(combos == 0.0, s.prior[vul], 1 - s.prior[vul]), axis=1)
    sim = SearchEnv(simple, EnvConfig(batch_size=len(combos), expected_capture=True))
    start = sim.continue_from(env.knowledge, np.zeros(len(combos), np.int64), u)
    first = base.act(start, np.random.default_rng(0))
    cost = expected_remaining_time(sim, start, first, base, np.random.default_rng(0))
    assert float((w * cost).sum() / w.sum()) == pytest.approx(exact, abs=1e-9)


@pytest.mark.parametrize('kw, needle', [
    ({'expected_capture': False}, 'expected_capture'),
    ({'rows': np.array([0, 1])}, 'rows must be [3]'),
    ({'uniforms': np.zeros((3, 2))}, 'uniforms'),
])
def test_continuation_bad_input_is_one_clear_error_and_changes_nothing(simple, kw, needle):
    env, obs, _ = _mid_episode(simple)
    before = {n: getattr(env.knowledge, n).copy() for n in ('status', 'positions', 'belief', 't')}
    sim = SearchEnv(simple, EnvConfig(batch_size=3, expected_capture=kw.get('expected_capture', True)))
    args = {'rows': np.array([0, 1, 2]), 'uniforms': np.zeros((3, env.static.E))}
    args.update({k: v for k, v in kw.items() if k in args})
    with pytest.raises(ValueError, match=needle.replace('[', r'\[').replace(']', r'\]')):
        sim.continue_from(env.knowledge, args['rows'], args['uniforms'])
    assert sim.knowledge is None
    for n, v in before.items():
        np.testing.assert_array_equal(getattr(env.knowledge, n), v)


def test_lookahead_moves_are_valid_and_never_read_the_truth(simple):
    env, obs, base = _mid_episode(simple, steps=1)
    la = RolloutLookahead(simple, base, samples=4)
    a = la.actions(env.knowledge, obs, ~env.done, np.random.default_rng(1))
    assert a.shape == (env.B, env.static.N)
    assert np.take_along_axis(obs.action_mask, a[..., None], axis=2).all()
    env.truth[:] = ~env.truth | ~env.static.vulnerable[None]   # flip every vulnerable edge's truth
    env.target[:] = 0
    b = la.actions(env.knowledge, obs, ~env.done, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)


def test_lookahead_improves_on_its_base_in_every_case(simple):
    # the rollout property (lookahead over exact continuation values is never worse than its base):
    # the map's one vulnerable edge has 2 outcomes, both scored, and the cases are enumerated
    base = resolve('baseline:optimistic', simple)
    cases = enumerate_cases(simple)

    class Planner:
        name = 'lookahead'

        def __init__(self):
            self.la, self.env = RolloutLookahead(simple, base, samples=64), None

        def act(self, obs, rng, greedy=True):
            return self.la.actions(self.env.knowledge, obs, ~self.env.done, rng)
    p = Planner()
    env = SearchEnv(simple, EnvConfig(batch_size=len(cases), seed=0))
    from stage_planner.core.rollout import record, reset_cases
    p.env = env
    r = record(env, reset_cases(env, cases, 0), p, np.random.default_rng(0))
    la_mean = summarise(cases, r).mean_capture_time
    base_mean = summarise(cases, run_cases(simple, base, cases)).mean_capture_time
    assert la_mean < base_mean - 0.1     # strictly better here: the optimistic route gambles on the edge


def test_lookahead_rejects_bad_samples(simple):
    with pytest.raises(ValueError, match='samples'):
        RolloutLookahead(simple, resolve('baseline:optimistic', simple), samples=0)


def test_knowledge_from_an_observation_is_the_knowledge_it_was_built_from():
    from stage_planner.core.env import Knowledge
    topo = load_map('office')
    env = SearchEnv(topo, EnvConfig(batch_size=16, seed=2))
    obs = env.reset()
    base = resolve('baseline:optimistic', topo)
    for _ in range(8):
        obs, _, _, _ = env.step(base.act(obs, np.random.default_rng(0)))
    k = Knowledge.from_observation(env.static, obs)
    assert env.knowledge.mediators.any()      # some reveal recorded a drop set: the case that matters
    for name in ('status', 'positions', 'belief', 't', 'mediators', 'dist', 'dist_opt'):
        np.testing.assert_array_equal(getattr(k, name), getattr(env.knowledge, name), err_msg=name)
    with pytest.raises(ValueError, match='not of map'):
        Knowledge.from_observation(SearchEnv(load_map('simple_case'), EnvConfig(batch_size=1)).static, obs)


def test_lookahead_policy_is_a_policy_deterministic_in_the_observation(simple):
    from stage_planner.core.evaluate import evaluate
    from stage_planner.planners.lookahead import LookaheadPolicy
    base = resolve('baseline:optimistic', simple)
    pol = LookaheadPolicy(simple, base, samples=4)
    env, obs, _ = _mid_episode(simple, steps=1)
    a = pol.act(obs, np.random.default_rng(1))
    np.testing.assert_array_equal(a, pol.act(obs, np.random.default_rng(2)))   # the rng passed is not used
    assert np.take_along_axis(obs.action_mask, a[..., None], axis=2).all()
    # exact continuation values (one vulnerable edge, 4 >= 2 outcomes): better on average; a short
    # list can go either way, so enough episodes for the mean
    r1, r2 = (evaluate(simple, p, 400, seed=1, batch=200).mean_capture_time for p in (pol, base))
    assert r1 < r2


def _office_mid_episode(B=3, steps=3):
    topo = load_map('office', ScenarioOverrides(num_robots=3))
    env, obs, base = _mid_episode(topo, steps=steps, B=B, seed=5)
    return topo, env, obs, base


def test_graph_outcomes_are_every_outcome_with_its_prior_weight_when_few_else_merged_draws():
    topo, env, obs, _ = _office_mid_episode(B=4, steps=2)
    k, s = env.knowledge, env.static
    eps = np.arange(env.B)
    unc = (k.status == 0) & s.vulnerable[None]
    n_out = 2 ** unc.sum(axis=1)
    uni, w, start, count = graph_outcomes(k, eps, 16, np.random.default_rng(0))     # 4 edges: 16 >= all
    np.testing.assert_array_equal(count, n_out)
    for b in eps:
        rows = slice(start[b], start[b] + count[b])
        passable = uni[rows] < s.prior[None]
        pats = {tuple(p) for p in passable[:, unc[b]]}
        assert len(pats) == n_out[b]                                   # each joint outcome once
        want = np.prod(np.where(passable[:, unc[b]], s.prior[unc[b]], 1 - s.prior[unc[b]]), axis=1)
        np.testing.assert_allclose(w[rows], want)
        assert w[rows].sum() == pytest.approx(1.0)
    uni, w, start, count = graph_outcomes(k, eps, 3, np.random.default_rng(0))      # too many: 3 draws
    assert (count <= 3).all() and (count[n_out > 3] >= 1).all()
    for b in eps:
        assert w[start[b]:start[b] + count[b]].sum() == pytest.approx(1.0)
        np.testing.assert_allclose(w[start[b]:start[b] + count[b]] * 3, np.round(w[start[b]:start[b] + count[b]] * 3))


def _team_move_cost(topo, env, base, first):
    """[B] exact expected remaining time of the team moves ``first [B, N]``, then the base."""
    uni, w, start, count = graph_outcomes(env.knowledge, np.arange(env.B), 64, np.random.default_rng(0))
    owner = np.repeat(np.arange(env.B), count)
    sim = SearchEnv(topo, EnvConfig(batch_size=len(owner), expected_capture=True))
    o = sim.continue_from(env.knowledge, owner, uni)
    t = expected_remaining_time(sim, o, first[owner], base, np.random.default_rng(0))
    return np.bincount(owner, weights=w * t, minlength=env.B)


def test_exact_lookahead_is_rng_free_no_worse_than_its_base_and_the_last_robot_best_responds():
    topo, env, obs, base = _office_mid_episode()
    la = RolloutLookahead(topo, base, samples=16)        # 4 vulnerable edges: every outcome scored
    a = la.actions(env.knowledge, obs, ~env.done, np.random.default_rng(1))
    np.testing.assert_array_equal(a, la.actions(env.knowledge, obs, ~env.done, np.random.default_rng(2)))
    cost = _team_move_cost(topo, env, base, a)
    assert (cost <= _team_move_cost(topo, env, base, base.act(obs, np.random.default_rng(0))) + 1e-9).all()
    last = env.static.N - 1
    for slot in range(env.static.A):                     # no other move of the last robot is better
        ok = obs.action_mask[:, last, slot]
        other = a.copy()
        other[ok, last] = slot
        if ok.any():
            assert (cost[ok] <= _team_move_cost(topo, env, base, other)[ok] + 1e-9).all()


def test_lookahead_policy_in_the_evaluator_plans_only_the_running_episodes(simple, monkeypatch):
    from stage_planner.core.evaluate import evaluate
    from stage_planner.planners.lookahead import LookaheadPolicy
    base = resolve('baseline:optimistic', simple)
    told, blind = LookaheadPolicy(simple, base, samples=2), LookaheadPolicy(simple, base, samples=2)
    blind.takes_live = False                       # as a policy that is not told which episodes run
    planned = []
    real = RolloutLookahead.actions
    monkeypatch.setattr(RolloutLookahead, 'actions',
                        lambda self, k, obs, live, rng: planned.append(int(np.sum(live))) or real(self, k, obs, live, rng))
    a = evaluate(simple, told, 40, seed=3, batch=20)
    n_told, planned[:] = sum(planned), []
    b = evaluate(simple, blind, 40, seed=3, batch=20)
    np.testing.assert_array_equal(a.capture_times, b.capture_times)     # the finished episodes' moves are ignored
    assert n_told < sum(planned)


def test_lookahead_leaves_the_base_move_only_for_more_than_min_gain():
    topo, env, obs, base = _office_mid_episode()
    want = base.act(obs, np.random.default_rng(0))
    la = RolloutLookahead(topo, base, samples=16, min_gain=1e9)      # no move gains a billion moves
    np.testing.assert_array_equal(la.actions(env.knowledge, obs, ~env.done, np.random.default_rng(1)), want)
    a = RolloutLookahead(topo, base, samples=16).actions(env.knowledge, obs, ~env.done, np.random.default_rng(1))
    cost, base_cost = (_team_move_cost(topo, env, base, x) for x in (a, want))
    moved = (a != want).any(axis=1)
    assert (cost[moved] < base_cost[moved]).all() and (cost[~moved] == base_cost[~moved]).all()
    with pytest.raises(ValueError, match='min_gain must be >= 0'):
        RolloutLookahead(topo, base, samples=4, min_gain=-0.1)
