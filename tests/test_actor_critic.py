"""Actor masking/sampling, critic counterfactual Q vs brute force, Eq. 13 entropy sign."""
import itertools

import numpy as np
import pytest
import torch

from stage_planner.learning.actor import Actor, ActorConfig, masked_entropy, masked_log_probs
from stage_planner.learning.critic import Critic, CriticConfig, counterfactual_baseline
from stage_planner.learning.encoder import EncoderConfig
from stage_planner.learning.gat import path_graph_adj

B, N, n, M, A, FT, FS = 3, 2, 7, 2, 4, 6, 3


def _inputs(seed=0):
    g = torch.Generator().manual_seed(seed)
    team = torch.randn(B, n, FT, generator=g)
    selff = torch.randn(B, N, n, FS, generator=g)
    adj = path_graph_adj(n, B)
    lr = torch.eye(n + M, dtype=torch.bool).expand(B, -1, -1).clone()
    lr[:, n, 0] = True
    lr[:, 4, n] = True
    pos = torch.randint(0, n, (B, N), generator=g)
    act_nodes = torch.randint(0, n, (B, N, A), generator=g)
    act_nodes[..., 0] = pos
    mask = torch.rand(B, N, A, generator=g) < 0.5
    mask[..., 0] = True
    t = torch.randint(0, 10, (B,), generator=g)
    return team, selff, adj, lr, act_nodes, mask, pos, t


def _actor(**enc):
    torch.manual_seed(0)
    return Actor(ActorConfig(f_team=FT, f_self=FS, num_robots=N, horizon=10,
                             encoder=EncoderConfig(hidden=16, heads=2, **enc)))


def _critic():
    torch.manual_seed(1)
    return Critic(CriticConfig(f_team=FT, num_robots=N, horizon=10, encoder=EncoderConfig(hidden=16, heads=2)))


@pytest.mark.parametrize('enc', [{}, {'long_range': False}, {'bi_scale': False}])
def test_actor_shapes_and_masking(enc):
    team, selff, adj, lr, an, mask, pos, t = _inputs()
    logits = _actor(**enc)(team, selff, adj, lr, an, mask, pos, t)
    assert logits.shape == (B, N, A)
    assert torch.isneginf(logits[~mask]).all()
    assert torch.isfinite(logits[mask]).all()


def test_single_valid_slot_no_nan():
    team, selff, adj, lr, an, mask, pos, t = _inputs()
    mask = torch.zeros_like(mask)
    mask[..., 0] = True
    actor = _actor()
    logits = actor(team, selff, adj, lr, an, mask, pos, t)
    logp = masked_log_probs(logits, mask)
    assert torch.allclose(logp[..., 0], torch.zeros(B, N))
    ent = masked_entropy(logp, mask)
    assert torch.isfinite(ent).all() and torch.allclose(ent, torch.zeros(B, N))
    loss = -(logp[..., 0] + 0.1 * ent).sum()
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in actor.parameters() if p.grad is not None)


def test_masked_actions_never_sampled():
    team, selff, adj, lr, an, mask, pos, t = _inputs(3)
    with torch.no_grad():
        logits = _actor()(team, selff, adj, lr, an, mask, pos, t)
    probs = torch.softmax(logits, -1)
    g = torch.Generator().manual_seed(0)
    s = torch.multinomial(probs.view(-1, A), 20000, replacement=True, generator=g).view(B, N, -1)
    hit = torch.zeros(B, N, A, dtype=torch.bool)
    hit.scatter_(2, s, True)
    assert not (hit & ~mask).any()
    assert (hit == mask).all()          # and every valid slot does get sampled


def test_learned_policy_never_picks_masked_slot():
    from stage_planner.learning.learned_policy import LearnedPolicy
    from stage_planner.core.policy import sample_masked
    team, selff, adj, lr, an, mask, pos, t = _inputs(4)
    with torch.no_grad():
        logits = _actor()(team, selff, adj, lr, an, mask, pos, t).double().numpy()
    rng = np.random.default_rng(0)
    lg = np.where(np.isfinite(logits), logits, -1e30)
    for _ in range(2000):
        a = sample_masked(lg, mask.numpy(), rng)
        assert np.take_along_axis(mask.numpy(), a[..., None], 2).all()


def test_actor_permutation_of_robots_uses_agent_id():
    """Same features for both robots still give different logits (agent-id one-hot)."""
    team, selff, adj, lr, an, mask, pos, t = _inputs()
    selff[:, 1] = selff[:, 0]
    an[:, 1] = an[:, 0]
    mask[:, 1] = mask[:, 0]
    pos[:, 1] = pos[:, 0]
    with torch.no_grad():
        lg = _actor()(team, selff, adj, lr, an, mask, pos, t)
    assert not torch.allclose(lg[:, 0][mask[:, 0]], lg[:, 1][mask[:, 1]])


def test_counterfactual_q_matches_brute_force():
    team, selff, adj, lr, an, mask, pos, t = _inputs(5)
    critic = _critic()
    g = torch.Generator().manual_seed(9)
    actions = torch.randint(0, A, (B, N), generator=g)
    with torch.no_grad():
        q_cf = critic.counterfactual_q(team, adj, lr, pos, an, t, actions)
        assert q_cf.shape == (B, N, A)
        for i in range(N):
            for u in range(A):
                a2 = actions.clone()
                a2[:, i] = u
                q = critic.q_value(team, adj, lr, pos, an, t, a2)
                assert torch.allclose(q_cf[:, i, u], q, atol=1e-5)
        # Eq. 10 baseline = sum_u pi(u) Q(s, (u, a^-i)) by enumeration
        logits = torch.randn(B, N, A, generator=g)
        logp = masked_log_probs(logits, mask)
        b = counterfactual_baseline(q_cf, logp)
        for bb, i in itertools.product(range(B), range(N)):
            ref = 0.0
            for u in range(A):
                if mask[bb, i, u]:
                    a2 = actions[bb:bb + 1].clone()
                    a2[0, i] = u
                    ref += logp[bb, i, u].exp() * critic.q_value(
                        team[bb:bb + 1], adj[bb:bb + 1], lr[bb:bb + 1], pos[bb:bb + 1], an[bb:bb + 1],
                        t[bb:bb + 1], a2)[0]
            assert torch.allclose(b[bb, i], ref, atol=1e-5)


def test_q_depends_on_actions():
    team, selff, adj, lr, an, mask, pos, t = _inputs(6)
    critic = _critic()
    a0 = torch.zeros(B, N, dtype=torch.long)
    a1 = torch.full((B, N), A - 1)
    with torch.no_grad():
        assert not torch.allclose(critic.q_value(team, adj, lr, pos, an, t, a0),
                                  critic.q_value(team, adj, lr, pos, an, t, a1))


def _eq13_expected_grad_step(beta):
    """Exact expectation over actions of the Eq. 13 surrogate with A = 0; returns entropy before/after."""
    torch.manual_seed(0)
    logits = torch.randn(5, 4, requires_grad=True)
    mask = torch.ones(5, 4, dtype=torch.bool)
    mask[0, 2:] = False
    logp = masked_log_probs(logits, mask)
    h0 = masked_entropy(logp.detach(), mask).sum()
    adv = torch.zeros(5, 4)
    coef = (adv - beta * logp).detach().masked_fill(~mask, 0.0)
    lp = logp.masked_fill(~mask, 0.0)
    surrogate = (logp.exp().detach() * coef * lp).sum()     # E_a[(A - beta log pi) log pi]
    (-surrogate).backward()                                 # loss = -surrogate
    with torch.no_grad():
        new = logits - 0.1 * logits.grad
    h1 = masked_entropy(masked_log_probs(new, mask), mask).sum()
    return float(h0), float(h1)


def test_eq13_entropy_term_increases_entropy_when_advantage_zero():
    h0, h1 = _eq13_expected_grad_step(beta=0.5)
    assert h1 > h0
    h0, h1 = _eq13_expected_grad_step(beta=0.0)
    assert h1 == pytest.approx(h0)


def test_trainer_actor_loss_raises_entropy_when_advantage_zero():
    """The trainer's loss (Eq. 13) with A = 0: one gradient step increases the policy entropy
    (Monte-Carlo over many sampled actions); beta = 0 gives no gradient."""
    from stage_planner.learning.train import actor_loss
    torch.manual_seed(0)
    base = torch.tensor([[2.0, 0.5, -1.0, 0.0]])
    mask = torch.tensor([[True, True, True, False]])
    S = 20000
    logits = base.repeat(S, 1).view(S, 1, 4).clone().requires_grad_(True)
    m = mask.repeat(S, 1).view(S, 1, 4)
    logp = masked_log_probs(logits, m)
    g = torch.Generator().manual_seed(1)
    actions = torch.multinomial(logp.detach().exp().view(S, 4), 1, generator=g).view(S, 1)
    adv = torch.zeros(S, 1)
    actor_loss(logp, actions, adv, beta=0.5).backward()
    step = logits.grad.sum(0)                    # total gradient on the shared logits
    h0 = masked_entropy(masked_log_probs(base, mask), mask)
    h1 = masked_entropy(masked_log_probs(base - 0.5 * step, mask), mask)
    assert h1 > h0 + 1e-3
    logits.grad = None
    logp = masked_log_probs(logits, m)
    actor_loss(logp, actions, adv, beta=0.0).backward()
    assert torch.allclose(logits.grad, torch.zeros_like(logits.grad))


def test_trainer_actor_loss_follows_advantage():
    from stage_planner.learning.train import actor_loss
    logits = torch.zeros(1, 1, 3, requires_grad=True)
    mask = torch.ones(1, 1, 3, dtype=torch.bool)
    logp = masked_log_probs(logits, mask)
    actor_loss(logp, torch.tensor([[1]]), torch.tensor([[1.0]]), beta=0.0).backward()
    assert logits.grad[0, 0, 1] < 0 < logits.grad[0, 0, 0]   # descent raises the chosen slot


def test_belief_distance_features_small_and_large_paths_agree():
    """The vectorised (n <= 256) and per-episode (large n) paths compute the same features."""
    from topo_map.loader import ScenarioOverrides, load_map
    from stage_planner.core.env import EnvConfig, SearchEnv
    from stage_planner.learning import learned_policy as lp
    topo = load_map('simple_case', ScenarioOverrides(passable_prob=0.5))
    env = SearchEnv(topo, EnvConfig(batch_size=16, seed=3))
    obs = env.reset()
    rng = np.random.default_rng(0)
    from stage_planner.core.policy import RandomPolicy
    for _ in range(3):
        obs, _, _, _ = env.step(RandomPolicy().act(obs, rng))
    small = lp.belief_distance_features(obs)
    # reference: the per-episode support-column computation used for large maps
    B, n = obs.belief.shape
    ref = np.empty_like(small)
    for k in range(B):
        supp = np.flatnonzero(obs.belief[k] > 0)
        d = np.minimum(obs.dist[k][:, supp], n)
        do = np.minimum(obs.dist_opt[k][:, supp], n)
        ref[k, :, 0] = d @ obs.belief[k, supp] / n
        ref[k, :, 1] = do @ obs.belief[k, supp] / n
        ref[k, :, 2] = do.min(axis=1) / n if len(supp) else 1.0
    assert np.allclose(small, ref, atol=1e-6)
    assert small.shape == (16, topo.num_nodes, lp.EXTRA_TEAM)
    assert ((small >= 0) & (small <= 1)).all()
