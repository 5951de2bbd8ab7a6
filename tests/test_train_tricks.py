"""The trainer's named tricks: exploring starts, expected-capture
(Rao-Blackwellised) rollouts, imitation -- each against a hand-worked or
brute-force value, plus their config refusals."""

import numpy as np
import pytest
import torch

from topo_map.loader import ScenarioOverrides, load_map
from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
from stage_planner.learning.learned_policy import actor_args
from stage_planner.planners.baselines import BASELINES
from stage_planner.learning.train import Trainer
from stage_planner.learning.train_config import ConfigError, TrainConfig


@pytest.fixture(scope='module')
def simple():
    return load_map('simple_case', ScenarioOverrides(passable_prob=0.5))


def _slot(obs, robot, node_dense):
    return list(obs.action_nodes[0, robot]).index(node_dense)


def _drive(topo, env, obs, plan):
    """Step B = 1 episode along ``plan`` = [(r1 node id, r2 node id), ...]; returns survivals."""
    surv = []
    for a, b in plan:
        act = np.array([[_slot(obs, 0, topo.index(a)), _slot(obs, 1, topo.index(b))]])
        obs, _, _, info = env.step(act)
        surv.append(float(info['survival'][0]))
        if env.done.all():
            break
    return obs, surv


def test_expected_capture_survival_hand_worked(simple):
    # prior 0.6 at node 7, 0.4 at node 17; robot 1 reaches 7 at t = 2, robot 2 reaches 17 at t = 11
    long_route = [5, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17]
    r1 = [6, 7] + [7] * 9
    env = SearchEnv(simple, EnvConfig(batch_size=1, expected_capture=True))
    obs = env.reset(Scenario.from_ids(simple, blocked=[(3, 16)], target=7, seed=0))
    obs, surv = _drive(simple, env, obs, list(zip(r1, long_route)))
    assert surv[0] == pytest.approx(1.0) and surv[1] == pytest.approx(0.4)   # 7 found empty w.p. 0.4
    assert all(s == pytest.approx(1.0) for s in surv[2:10]) and surv[10] == pytest.approx(0.0)
    assert env.done.all() and not env.captured.any()      # the target at 7 was never "caught"
    alive = np.cumprod([1.0] + surv[:-1])
    assert alive.sum() == pytest.approx(0.6 * 2 + 0.4 * 11)   # = E[capture time] of this plan


def test_expected_capture_matches_sampled_mean(simple):
    """Sum of alive probabilities == the sampled mean capture time of the same fixed plan."""
    plan = list(zip([6, 7, 6, 3, 16, 17], [5, 8, 9, 10, 11, 12]))
    env = SearchEnv(simple, EnvConfig(batch_size=1, expected_capture=True))
    rb = []
    for ok in (True, False):
        obs = env.reset(Scenario.from_ids(simple, passable=[(3, 16)] if ok else [],
                                          blocked=[] if ok else [(3, 16)], seed=0))
        if not ok:   # robot 1 cannot cross a blocked edge: it waits at 3
            plan_b = list(zip([6, 7, 6, 3, 3, 3, 3, 3, 3, 3, 3], [5, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17]))
            _, surv = _drive(simple, env, obs, plan_b)
        else:
            _, surv = _drive(simple, env, obs, plan)
        rb.append(np.cumprod([1.0] + surv[:-1]).sum())
    # passable: 0.6 * 2 + 0.4 * 6; blocked: 0.6 * 2 + 0.4 * 11 (hand-worked)
    assert rb == pytest.approx([3.6, 5.6])


@pytest.mark.parametrize('passable', [True, False])
def test_expected_capture_exact_for_random_walk_target(passable):
    """Random-walk target: the posterior is propagated on the TRUE graph, so the sum of alive
    probabilities of a deterministic plan equals its sampled mean capture time (whatever the team
    believes about unknown edges)."""
    from topo_map.loader import map_from_dict, map_to_dict
    from stage_planner.planners.baselines import OptimisticPlanner
    d = map_to_dict(load_map('simple_case'))
    d['scenario']['target_motion'] = {'model': 'random_walk'}
    topo = map_from_dict(d, 'simple_rw')
    edge = dict(passable=[(3, 16)]) if passable else dict(blocked=[(3, 16)])
    pol, rng = OptimisticPlanner(), np.random.default_rng(0)
    env = SearchEnv(topo, EnvConfig(batch_size=1, expected_capture=True))
    obs = env.reset(Scenario.from_ids(topo, seed=0, **edge))
    alive, total = 1.0, 0.0
    while not env.done.all():
        total += alive
        obs, _, _, info = env.step(pol.act(obs, rng))
        alive *= float(info['survival'][0])
    sampled = SearchEnv(topo, EnvConfig(batch_size=4000, seed=1))
    obs = sampled.reset(Scenario.from_ids(topo, seed=1, **edge))
    while not sampled.done.all():
        obs, _, _, _ = sampled.step(pol.act(obs, rng))
    ct = sampled.capture_time.astype(float)
    assert total == pytest.approx(ct.mean(), abs=4 * ct.std() / np.sqrt(len(ct)))


def test_exploring_prefix_rows(simple):
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=16, explore_frac=1.0, explore_max_steps=1)
    tr = Trainer(cfg, simple)
    ro = tr.rollout()
    assert not ro['learn'][0].any()                      # step 0 of every episode is the random prefix
    assert torch.equal(ro['critic_row'][0], ro['live'][0])   # ... and it is a critic row
    assert torch.equal(ro['learn'][1:], ro['live'][1:])
    lens = Trainer(TrainConfig(explore_frac=0.5, explore_max_steps=3), simple).exploring_prefix(4000)
    assert set(np.unique(lens)) == {0, 1, 2, 3}
    assert abs((lens == 0).mean() - 0.5) < 0.05
    assert (Trainer(TrainConfig(), simple).exploring_prefix(100) == 0).all()   # default: off


@pytest.mark.parametrize('field, value, words', [
    ('explore_frac', 1.5, 'explore_frac'),
    ('explore_max_steps', 0, 'explore_max_steps'),
    ('explore_mode', 'bogus', 'explore_mode'),
    ('imitation', 'exact', 'imitation must be'),
    ('imitation_weight', -1.0, 'imitation_weight'),
    ('imitation_steps', -1, 'imitation_steps'),
    ('imitation_updates', 0, 'imitation_updates'),
    ('imitation_pretrain_steps', -1, 'imitation_pretrain_steps must be >= 0'),
    ('imitation_pretrain_steps', 10, 'imitation_pretrain_steps needs imitation: milp'),
    ('dagger_rounds', -1, 'dagger_rounds must be >= 0'),
    ('dagger_rounds', 2, 'dagger_rounds needs imitation_pretrain_steps > 0'),
    ('anchor_kl', -0.1, 'anchor_kl must be >= 0'),
    ('anchor_kl', 0.5, 'anchor_kl needs imitation_pretrain_steps > 0'),
    ('actor_lr_after_imitation', 0.0, 'actor_lr_after_imitation must be > 0'),
])
def test_trick_fields_validated(field, value, words):
    with pytest.raises(ConfigError, match=words):
        TrainConfig.from_dict({field: value}).validate()


def test_optional_fields_must_be_numbers():
    with pytest.raises(ConfigError, match='passable_prob must be a number or null'):
        TrainConfig.from_dict({'passable_prob': 'low'})
    with pytest.raises(ConfigError, match='num_robots must be an integer or null'):
        TrainConfig.from_dict({'num_robots': 2.5})


def test_all_tricks_train_smoke(simple):
    """Two updates with every trick on run end to end (shapes and code paths, not quality)."""
    cfg = TrainConfig(passable_prob=0.5, updates=2, batch_episodes=8, critic_warmup=0, explore_frac=0.5,
                      expected_capture=True,
                      explore_mode='goal', explore_learn_followers=True, imitation='conservative',
                      imitation_steps=1)
    tr = Trainer(cfg, simple)
    for k in range(2):
        st = tr.update(k)
        assert np.isfinite(st['critic_loss']) and np.isfinite(st['actor_loss'])


def test_explore_learn_followers_rows(simple):
    """Goal-mode prefix: with the flag, the explorer's teammates (and only they) are learned from in
    the prefix, the same robots on every prefix step, and the critic trains on every live step;
    without it no prefix action is learned from."""
    base = dict(passable_prob=0.5, batch_episodes=32, explore_frac=1.0, explore_mode='goal', explore_max_steps=3)
    for flag in (False, True):
        ro = Trainer(TrainConfig(explore_learn_followers=flag, **base), simple).rollout()
        pre = ro['live'] & ~ro['learn']                         # [S, B] prefix rows
        lr = ro['learn_robot']                                   # [S, B, N]
        assert lr[ro['learn']].all()                            # after the prefix: every robot
        if not flag:
            assert not lr[pre].any()
            continue
        assert torch.equal(ro['critic_row'], ro['live'])
        for b in range(32):
            rows = lr[pre[:, b], b]
            assert len(rows) >= 1 and (rows == rows[0]).all()    # the same followers all prefix long
        assert lr[pre].any() and not lr[pre].all()               # some robots follow, some explore


def test_imitation_schedule():
    cfg = TrainConfig(imitation='optimistic', imitation_weight=2.0, imitation_updates=4, updates=10)
    assert [cfg.imitation_coef(k) for k in (0, 2, 4, 9)] == [2.0, 1.0, 0.0, 0.0]
    assert TrainConfig().imitation_coef(0) == 0.0          # off by default


def test_imitation_teacher_acts_on_the_state_the_actor_saw(simple):
    """The recorded teacher action of step 0 is the optimistic planner's on the reset observation
    (not on the next one), and it is always a valid slot."""
    from stage_planner.planners.baselines import OptimisticPlanner
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=16, imitation='optimistic')
    tr = Trainer(cfg, simple)
    ro = tr.rollout()
    obs0 = SearchEnv(simple, EnvConfig(batch_size=16, seed=cfg.seed)).reset()
    assert torch.equal(ro['teacher'][0], torch.from_numpy(OptimisticPlanner().act(obs0)))
    live = ro['live']
    ok = ro['action_mask'].gather(-1, ro['teacher'].unsqueeze(-1)).squeeze(-1)
    assert ok[live].all()


@pytest.mark.slow
def test_imitation_lowers_the_teacher_cross_entropy(simple):
    """Imitation only (policy gradient still in its warm-up): the cross-entropy falls."""
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=16, imitation='optimistic', imitation_updates=50,
                      imitation_steps=2, critic_warmup=50, lr_actor=3e-3, lr_encoder=3e-3)
    tr = Trainer(cfg, simple)
    ces = [tr.update(k)['imitation_ce'] for k in range(8)]
    assert ces[-1] < 0.7 * ces[0]
    assert 'actor_loss' in tr.update(8)


def test_goal_exploration_walks_shortest_path(simple):
    tr = Trainer(TrainConfig(passable_prob=0.5, explore_mode='goal'), simple)
    env = SearchEnv(simple, EnvConfig(batch_size=1))
    obs = env.reset(Scenario.from_ids(simple, blocked=[(3, 16)], seed=0))
    actor = torch.full((1, 2, simple_A(obs)), 0.25)
    goals = np.array([[simple.index(7), -1]])
    p = tr._explore_probs(obs, goals, actor)
    nodes = [simple.node_ids[int(u)] for u in obs.action_nodes[0, 0]]
    assert p[0, 0, nodes.index(6)] == 1.0                  # 1 -> 6 -> 7 is the only shortest path
    assert torch.equal(p[0, 1], actor[0, 1])               # no goal: the actor's distribution
    goals = np.array([[simple.index(1), simple.index(17)]])   # robot 1 is at its goal: stays
    p = tr._explore_probs(obs, goals, actor)
    assert p[0, 0, 0] == 1.0
    nodes2 = [simple.node_ids[int(u)] for u in obs.action_nodes[0, 1]]
    assert p[0, 1, nodes2.index(5)] == 1.0                 # 2 -> 5 -> 8 ... (3-16 blocked)
    uni = Trainer(TrainConfig(passable_prob=0.5), simple)._explore_probs(obs, goals, actor)
    m = torch.from_numpy(obs.action_mask).float()
    assert torch.allclose(uni, m / m.sum(-1, keepdim=True))


def simple_A(obs):
    return obs.action_mask.shape[-1]


@pytest.mark.slow
def test_milp_imitation_learns_the_milp_demonstrations(simple):
    """imitation='milp': the demonstration rows are the MILP's own greedy episodes (valid slots,
    one row per live step), and imitation steps lower the cross-entropy on them."""
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=8, imitation='milp', imitation_demo_episodes=6,
                      milp_horizon=4, imitation_steps=5, imitation_rows=64, critic_warmup=10)
    tr = Trainer(cfg, simple)
    d = tr.demo
    R = len(d['teacher'])
    assert R >= 6 and d['team_feat'].shape[0] == R and d['teacher'].shape == (R, simple.scenario.robots.__len__())
    assert d['action_mask'].gather(-1, d['teacher'].unsqueeze(-1)).all()      # the teacher's moves are valid
    with torch.no_grad():
        before = tr._imitation_ce(torch.log_softmax(tr.actor(*actor_args(d)), -1), d)
    for k in range(3):
        tr.update(k)
    with torch.no_grad():
        after = tr._imitation_ce(torch.log_softmax(tr.actor(*actor_args(d)), -1), d)
    assert after < before - 0.1, (before, after)


@pytest.mark.slow
def test_pretraining_clones_the_milp_before_any_rollout(simple):
    """imitation_pretrain_steps: behaviour cloning on the demonstrations alone (no rollout, the
    critic untouched), after which the greedy actor picks the MILP's action in most demo states."""
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=8, imitation='milp', imitation_demo_episodes=6,
                      milp_horizon=4, imitation_rows=64, imitation_pretrain_steps=60)
    tr = Trainer(cfg, simple)
    d = tr.demo
    critic = {k: v.clone() for k, v in tr.critic.state_dict().items()}
    with torch.no_grad():
        before = tr._imitation_ce(torch.log_softmax(tr.actor(*actor_args(d)), -1), d)
    ce = tr.pretrain()
    with torch.no_grad():
        logp = torch.log_softmax(tr.actor(*actor_args(d)), -1)
    assert ce is not None and ce < 0.5 * float(before), (before, ce)
    assert (logp.argmax(-1) == d['teacher']).float().mean() > 0.9
    assert tr.episodes_done == 0 and all(torch.equal(v, tr.critic.state_dict()[k]) for k, v in critic.items())
    assert Trainer(TrainConfig(), simple).pretrain() is None          # default: off


def test_dagger_rows_are_the_drivers_states_with_the_teachers_labels(simple):
    """demonstrations(teacher, driver): the episodes follow the driver, every row carries the
    teacher's action in that state. With the optimistic planner driving, the states equal those of
    its own demonstrations; with the conservative one labelling, the labels are its actions there."""
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=8, imitation_demo_episodes=12)
    tr = Trainer(cfg, simple)
    own = tr.demonstrations(BASELINES['optimistic']())
    mixed = tr.demonstrations(BASELINES['conservative'](), driver=BASELINES['optimistic']())
    for k in ('positions', 't', 'team_feat', 'action_mask'):
        assert torch.equal(own[k], mixed[k]), k
    assert not torch.equal(own['teacher'], mixed['teacher'])       # the two planners differ somewhere
    again = tr.demonstrations(BASELINES['conservative']())          # the conservative planner's own states
    assert not torch.equal(again['positions'], mixed['positions']) or len(again['t']) != len(mixed['t'])


@pytest.mark.slow
def test_dagger_round_adds_the_cloned_actors_states(simple):
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=8, imitation='milp', imitation_demo_episodes=6,
                      milp_horizon=4, imitation_rows=64, imitation_pretrain_steps=20, dagger_rounds=1)
    tr = Trainer(cfg, simple)
    n0 = len(tr.demo['teacher'])
    ce = tr.pretrain()
    assert ce is not None and len(tr.demo['teacher']) > n0 and tr.episodes_done == 0


def test_anchor_kl_is_zero_at_the_anchor_positive_elsewhere_and_ignores_invalid_slots():
    from stage_planner.learning.train import anchor_kl
    g = torch.Generator().manual_seed(0)
    mask = torch.rand(5, 2, 4, generator=g) > 0.3
    mask[..., 0] = True
    logits = torch.randn(5, 2, 4, generator=g).masked_fill(~mask, float('-inf'))
    logp = torch.log_softmax(logits, -1)
    assert float(anchor_kl(logits, logp, mask)) == pytest.approx(0.0, abs=1e-6)
    other = torch.log_softmax(torch.randn(5, 2, 4, generator=g).masked_fill(~mask, float('-inf')), -1)
    kl = anchor_kl(logits, other, mask)
    assert torch.isfinite(kl) and float(kl) > 0


@pytest.mark.slow
def test_anchor_kl_freezes_the_cloned_actor_and_enters_the_actor_loss(simple):
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=8, imitation='milp', imitation_demo_episodes=6,
                      milp_horizon=4, imitation_rows=64, imitation_pretrain_steps=20, anchor_kl=0.5,
                      critic_warmup=0, imitation_updates=1)
    tr = Trainer(cfg, simple)
    assert tr.anchor is None
    tr.pretrain()
    frozen = {k: v.clone() for k, v in tr.anchor.state_dict().items()}
    assert all(torch.equal(v, tr.actor.state_dict()[k]) for k, v in frozen.items())
    stats = [tr.update(k) for k in range(3)]
    assert all('anchor_kl' in st for st in stats) and stats[-1]['anchor_kl'] > 0
    assert all(torch.equal(v, tr.anchor.state_dict()[k]) for k, v in frozen.items())   # the anchor stays
    assert Trainer(TrainConfig(), simple).anchor is None                               # default: off


def test_actor_lr_after_imitation_scales_both_actor_groups_once_the_weight_is_zero(simple):
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=4, imitation='optimistic', imitation_updates=2,
                      critic_warmup=0, lr_actor=3e-4, lr_encoder=1e-3, actor_lr_after_imitation=0.1)
    assert [cfg.actor_lr_scale(k) for k in range(4)] == [1.0, 1.0, 0.1, 0.1]
    assert TrainConfig(actor_lr_after_imitation=0.1).actor_lr_scale(5) == 1.0   # no imitation phase: no change
    tr = Trainer(cfg, simple)
    tr.update(1)
    assert [g['lr'] for g in tr.opt_a.param_groups] == [3e-4, 1e-3]
    tr.update(2)
    assert [g['lr'] for g in tr.opt_a.param_groups] == pytest.approx([3e-5, 1e-4])
    assert [g['lr'] for g in tr.opt_c.param_groups] == [1e-3, 1e-3]               # the critic keeps its rates


def test_training_says_what_runs_before_the_milp_demonstrations(simple):
    """The MILP demonstrations run before the first update (minutes on a large map): train() logs a
    line before them and one after (rows, solves, cache hits), ahead of any update's line."""
    from stage_planner.learning.train import train
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=4, updates=1, eval_every=1, eval_episodes=4,
                      imitation='milp', imitation_demo_episodes=2, milp_horizon=3, critic_warmup=0)
    lines = []
    out = train(cfg, simple, progress=False, log=lines.append)
    assert lines[0].startswith('stage-train: MILP demonstrations: 2 greedy episodes') and 'h = 3' in lines[0]
    assert ' demonstration rows from ' in lines[1] and 'MILP solves' in lines[1] and 'wall' in lines[1]
    assert all('update' not in l for l in lines[:2])
    # the teacher's solves stop at a wall-clock limit: the log and the card say how many did
    st = out['trainer'].milp.stats
    assert f'{st.time_limited} solves stopped at the 1 s limit, {st.fallbacks} without an incumbent' in lines[1]
    from stage_planner.learning.train import card_extra
    teacher = card_extra(out)['teacher']
    assert teacher['rows'] == len(out['trainer'].demo['teacher']) and teacher['solves'] == st.solves > 0
    assert teacher['steps_cut'] == [None] and {'time_limited', 'fallbacks', 'cache_hits'} <= set(teacher)


def test_a_trainer_without_milp_demonstrations_keeps_no_teacher_record(simple):
    from stage_planner.learning.train import card_extra, train
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=4, updates=1, eval_every=1, eval_episodes=4, critic_warmup=0)
    out = train(cfg, simple, progress=False, log=lambda s: None)
    assert 'teacher' not in card_extra(out) and card_extra(out)['updates_run'] == 1


def test_milp_demonstrations_stop_at_their_share_of_the_wall_budget(simple):
    """Past DEMO_BUDGET_SHARE of max_minutes the demonstration episodes stop at the current team step
    (after at least one): the rows so far are kept, the cut is recorded and logged, training goes on."""
    from stage_planner.learning.train import train
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=4, updates=1, eval_every=1, eval_episodes=4, max_minutes=1e-6,
                      imitation='milp', imitation_demo_episodes=3, milp_horizon=3, critic_warmup=0)
    lines = []
    out = train(cfg, simple, progress=False, log=lines.append)
    tr = out['trainer']
    assert tr.demo_steps_cut == [1] and len(tr.demo['teacher']) == 3        # every episode's first state
    assert 'stopped at team step 1 of the episodes: 50 % of max_minutes' in lines[1]
    assert out['updates_run'] == 1


def test_dagger_rounds_cut_by_the_wall_budget_are_logged(simple):
    """A DAgger round's demonstrations past the budget share stop like the first set's, and the
    cloning log line names each round that was cut."""
    from stage_planner.learning.train import train
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=4, updates=1, eval_every=1, eval_episodes=4, max_minutes=1e-6,
                      imitation='milp', imitation_demo_episodes=3, milp_horizon=3, critic_warmup=0,
                      imitation_pretrain_steps=2, dagger_rounds=2)
    lines = []
    out = train(cfg, simple, progress=False, log=lines.append)
    assert out['trainer'].demo_steps_cut == [1, 1, 1]
    cloning = next(l for l in lines if 'behaviour-cloning steps' in l)
    assert 'DAgger round 1: stopped at team step 1' in cloning and 'DAgger round 2: stopped at team step 1' in cloning


def test_the_clone_accuracy_is_logged_and_kept_and_an_underfit_clone_is_named(simple):
    """After the behaviour cloning the log line gives the share of demonstrated decisions where the
    greedy actor takes the teacher's action; below CLONE_FIT it says the clone has not fit yet."""
    from stage_planner.learning.train import CLONE_FIT, card_extra, train
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=4, updates=1, eval_every=1, eval_episodes=4,
                      imitation='milp', imitation_demo_episodes=3, milp_horizon=3, critic_warmup=0,
                      imitation_pretrain_steps=1)
    lines = []
    out = train(cfg, simple, progress=False, log=lines.append)
    acc = out['trainer'].clone_accuracy
    assert 0 <= acc <= 1 and card_extra(out)['teacher']['clone_accuracy'] == acc
    line = next(l for l in lines if 'behaviour-cloning steps' in l)
    assert f"takes the teacher's action in {100 * acc:.1f} %" in line
    assert ('has not fit its teacher yet' in line) == (acc < CLONE_FIT)


def test_demo_accuracy_is_the_share_of_decisions_where_the_greedy_actor_takes_the_teachers_action(simple):
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=4, imitation='milp', imitation_demo_episodes=3,
                      milp_horizon=3, critic_warmup=0, imitation_pretrain_steps=0)
    tr = Trainer(cfg, simple)
    with torch.no_grad():
        hit = (tr.actor(*actor_args(tr.demo)).argmax(-1) == tr.demo['teacher']).float().mean()
    assert tr.demo_accuracy() == pytest.approx(float(hit))
    tr.cloning_steps(200)                                   # cloning fits the teacher: the share rises
    assert tr.demo_accuracy() > float(hit)


def test_cloning_steps_with_an_anchor_stay_nearer_the_anchor(simple):
    """The same cloning steps (same rows, same seed) from a perturbed actor toward the teacher, with
    and without a KL anchor to the perturbed start: with it the actor ends nearer its start."""
    import copy
    from stage_planner.learning.train import anchor_kl
    cfg = TrainConfig(passable_prob=0.5, batch_episodes=4, imitation='milp', imitation_demo_episodes=3,
                      milp_horizon=3, critic_warmup=0, imitation_pretrain_steps=0, seed=3)
    kl_after = []
    for weight in (0.0, 5.0):
        tr = Trainer(cfg, simple)
        with torch.no_grad():
            for p in tr.actor.parameters():
                p.add_(0.3 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
        start = copy.deepcopy(tr.actor).requires_grad_(False)
        tr.cloning_steps(100, anchor=start, anchor_weight=weight)
        with torch.no_grad():
            logp = torch.log_softmax(tr.actor(*actor_args(tr.demo)), -1)
            kl_after.append(float(anchor_kl(start(*actor_args(tr.demo)), logp, tr.demo['action_mask'])))
    assert kl_after[1] < 0.5 * kl_after[0], kl_after
