"""Team-distance features (stage_planner.learning.coordination) against brute force, and their wiring."""
import itertools

import numpy as np
import pytest
import torch

from topo_map.loader import ScenarioOverrides, load_map
from stage_planner.learning import coordination as co
from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
from stage_planner.learning.learned_policy import LearnedPolicy, actor_args, obs_tensors
from stage_planner.learning.train import build_models
from stage_planner.learning.train_config import TrainConfig


@pytest.fixture(scope='module')
def office_obs():
    topo = load_map('office', ScenarioOverrides(num_robots=3))
    env = SearchEnv(topo, EnvConfig(batch_size=3, seed=4))
    obs = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(3):   # a few random moves so positions and belief differ per episode
        m = obs.action_mask
        a = np.array([[rng.choice(np.flatnonzero(m[b, i])) for i in range(m.shape[1])] for b in range(m.shape[0])])
        obs, *_ = env.step(a)
    return obs


def _team(obs, b, nodes, which):
    n = obs.belief.shape[1]
    d = (obs.dist if which == 0 else obs.dist_opt)[b]
    return sum(obs.belief[b, w] * min(min(d[v, w], n) for v in nodes) for w in range(n)) / n


def test_features_match_brute_force(office_obs):
    obs = office_obs
    B, N, A = obs.action_nodes.shape
    ad = torch.from_numpy(co.action_distances(obs))
    bel = torch.from_numpy(obs.belief.astype(np.float32))
    actions = torch.from_numpy(np.argmax(obs.action_mask, -1))       # some valid slot each
    af = co.actor_features(ad, bel)
    jf = co.joint_features(ad, bel, actions)
    cf = co.counterfactual_features(ad, bel, actions)
    assert af.shape == (B, N, A, 2) and jf.shape == (B, 2) and cf.shape == (B, N, A, 2)
    for b in range(B):
        pos = list(obs.positions[b])
        nxt = [obs.action_nodes[b, i, actions[b, i]] for i in range(N)]
        for c in (0, 1):
            assert float(jf[b, c]) == pytest.approx(_team(obs, b, nxt, c), abs=1e-5)
            for i, a in itertools.product(range(N), range(A)):
                mine = obs.action_nodes[b, i, a]
                assert float(af[b, i, a, c]) == pytest.approx(
                    _team(obs, b, [mine] + [pos[j] for j in range(N) if j != i], c), abs=1e-5)
                assert float(cf[b, i, a, c]) == pytest.approx(
                    _team(obs, b, [mine] + [nxt[j] for j in range(N) if j != i], c), abs=1e-5)
    # the counterfactual row of the taken slot is the joint feature
    taken = cf.gather(2, actions.view(B, N, 1, 1).expand(B, N, 1, 2)).squeeze(2)
    assert torch.allclose(taken, jf.unsqueeze(1).expand(B, N, 2), atol=1e-6)


def test_lab_map_feature_prefers_the_uncovered_target():
    """Lab map, (8,15) blocked, robot 1 heading for 10: for robot 2 at 3, node 5 (towards 16) has the
    lower team distance although node 2 is nearer the belief mixture."""
    topo = load_map('lab_demo')
    env = SearchEnv(topo, EnvConfig(batch_size=1))
    obs = env.reset(Scenario.from_ids(topo, blocked=[(8, 15)], target=16, seed=0))
    slot = lambda i, v: list(obs.action_nodes[0, i]).index(topo.index(v))   # noqa: E731
    obs, *_ = env.step(np.array([[slot(0, 8), slot(1, 3)]]))
    ad = torch.from_numpy(co.action_distances(obs))
    bel = torch.from_numpy(obs.belief.astype(np.float32))
    act = torch.tensor([[slot(0, 9), 0]])
    cf = co.counterfactual_features(ad, bel, act)[0, 1, :, 0]
    assert cf[slot(1, 5)] < cf[slot(1, 2)]


def test_actor_with_team_distance_end_to_end(office_obs):
    obs = office_obs
    from stage_planner.core.observation import MapStatic
    topo = load_map('office', ScenarioOverrides(num_robots=3))
    static = MapStatic.from_topo(topo)
    actor, critic = build_models(TrainConfig(team_distance=True), static)
    assert actor.cfg.f_act == co.F_ACT and critic.cfg.f_joint == co.F_ACT
    ot = obs_tensors(obs, team_distance=True)
    lg = actor(*actor_args(ot))
    assert lg.shape == obs.action_mask.shape and torch.isneginf(lg[~torch.from_numpy(obs.action_mask)]).all()
    with pytest.raises(ValueError, match='needs act_feat'):
        actor(*actor_args(obs_tensors(obs)))
    a = torch.from_numpy(np.argmax(obs.action_mask, -1))
    args = (ot['team_feat'], ot['adj'], ot['lr_adj'], ot['positions'], ot['action_nodes'], ot['t'], a)
    q = critic.q_value(*args, coord=(ot['act_dist'], ot['belief']))
    q_cf = critic.counterfactual_q(*args, coord=(ot['act_dist'], ot['belief']))
    assert torch.allclose(q_cf.gather(-1, a.unsqueeze(-1)).squeeze(-1), q.unsqueeze(-1).expand_as(a).float(), atol=1e-5)
    with pytest.raises(ValueError, match='needs coord'):
        critic.q_value(*args)
    pol = LearnedPolicy(actor, static)       # the planner's path builds the same features
    assert pol.act(obs, np.random.default_rng(0)).shape == a.shape
