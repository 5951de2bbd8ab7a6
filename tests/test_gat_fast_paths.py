"""The fast paths of the GAT stack compute the same function as the plain dense path:

* the edge-list path (CSR index, :func:`gat.edge_index`) vs the dense path, forward and backward,
  for interleaved and tiled graph copies, several heads, nodes without in-edges, node permutations;
* the rows-only indices (:func:`gat.row_index`, :func:`gat.tree_index`) vs a full layer gathered;
* the encoder's ``query`` output vs its full output gathered, the actor and critic (which read the
  encoder at a few nodes, robots as tiled copies) vs the same networks run node by node;
* the adjacency cache, the batch de-duplication of :class:`LearnedPolicy` and the ELU.
"""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from stage_planner.learning import gat
from stage_planner.learning.actor import Actor, ActorConfig
from stage_planner.learning.critic import Critic, CriticConfig
from stage_planner.learning.encoder import BiScaleEncoder, EncoderConfig, elu, gather_nodes


def _rand_adj(B, n, p, seed, self_loops=True):
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(B, n, n, generator=g) < p
    return a | torch.eye(n, dtype=torch.bool) if self_loops else a


def _grads(out, inputs, seed=0):
    w = torch.randn(out.shape, generator=torch.Generator().manual_seed(seed))
    return torch.autograd.grad((out * w).sum(), inputs)


def _close(a, b, tol=1e-5):
    assert a.shape == b.shape
    assert torch.allclose(a, b, atol=tol, rtol=1e-4), (a - b).abs().max().item()


def test_edge_index_lists_every_edge_in_csr_order():
    for seed in range(12):
        g = torch.Generator().manual_seed(seed)
        Ba, n, G, H = (int(torch.randint(1, k, (), generator=g)) for k in (4, 9, 4, 4))
        adj = torch.rand(Ba, n, n, generator=g) < 0.3
        loops = bool(seed % 2)
        ei = gat.edge_index(adj, G, H, loops)
        a = adj | torch.eye(n, dtype=torch.bool) if loops else adj
        want = sorted((((ab * G + c) * n + v) * H + h, ((ab * G + c) * n + u) * H + h)
                      for ab, v, u in a.nonzero().tolist() for c in range(G) for h in range(H))
        assert list(zip(ei.row.tolist(), ei.col.tolist())) == want
        assert ei.crow.tolist() == np.searchsorted([r for r, _ in want], np.arange(ei.rows + 1)).tolist()
        # the transpose lists the same entries by column, perm_t pointing back at them
        tr = sorted((c, r, k) for k, (r, c) in enumerate(want))
        assert ei.col_t.tolist() == [x[1] for x in tr] and ei.perm_t.tolist() == [x[2] for x in tr]


@pytest.mark.parametrize('G,H,loops', [(1, 2, True), (3, 1, False)])
def test_edge_index_of_repeated_graphs_equals_the_direct_build(G, H, loops):
    # a batch of few distinct graphs (as G_t batches are) is indexed per distinct graph and assembled
    n = 40
    distinct = _rand_adj(5, n, 0.1, 7, self_loops=False)
    distinct[2, 3] = False                                   # a node without in-edges
    pick = torch.randint(0, 5, (120,), generator=torch.Generator().manual_seed(1))
    adj = distinct[pick]
    assert adj.shape[0] * n >= gat._DEDUP_MIN_ROWS           # the de-duplicating path
    got, want = gat.edge_index(adj, G, H, loops), gat._index_graphs(adj, G, H, loops)
    for field in ('crow', 'col', 'row', 'crow_t', 'col_t', 'perm_t'):
        assert torch.equal(getattr(got, field), getattr(want, field)), field
    assert (got.rows, got.cols, got.graphs, got.n, got.H) == (want.rows, want.cols, want.graphs, want.n, want.H)


@pytest.mark.parametrize('tiled', [False, True])
@pytest.mark.parametrize('heads,concat', [(1, True), (2, True), (3, False)])
def test_edge_path_equals_dense_forward_and_backward(tiled, heads, concat):
    torch.manual_seed(heads)
    Ba, G, n = 3, 2, 11
    adj = _rand_adj(Ba, n, 0.25, heads, self_loops=False)
    adj[1, 4] = False                                   # a node without in-edges: bias only
    layer = gat.GATLayer(5, 4, heads, concat=concat)
    x = torch.randn(Ba * G, n, 5, requires_grad=True)
    params = list(layer.parameters())
    d = layer(x, adj, sparse=False, tiled=tiled)
    s = layer(x, adj, sparse=True, tiled=tiled)
    _close(s, d)
    for a, b in zip(_grads(s, [x] + params), _grads(d, [x] + params)):
        _close(a, b, 1e-4)
    # tiled: graph b uses adjacency b % Ba; interleaved: b // G
    b = 4
    ref = layer(x[b:b + 1], adj[b % Ba if tiled else b // G][None], sparse=False)
    _close(s[b:b + 1], ref)


def test_edge_path_is_node_permutation_equivariant():
    torch.manual_seed(3)
    n = 13
    adj = _rand_adj(2, n, 0.3, 4)
    layer = gat.GATLayer(6, 3, 2)
    x = torch.randn(2, n, 6)
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(5))
    out = layer(x, adj, sparse=True)
    out_p = layer(x[:, perm], adj[:, perm][:, :, perm], sparse=True)
    _close(out[:, perm], out_p)


def test_edge_path_survives_logits_that_underflow_the_shift():
    """Rows whose logits lie far below the bound used as softmax shift fall back to the exact max."""
    layer = gat.GATLayer(2, 2, 1)
    with torch.no_grad():
        layer.lin.weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 1.0]]))
        layer.att_src.copy_(torch.tensor([[400.0, 0.0]]))
        layer.att_dst.zero_()
    n = 6
    adj = torch.eye(n, dtype=torch.bool)[None].clone()
    adj[0, 1, 2] = adj[0, 2, 1] = True
    x = torch.zeros(1, n, 2)
    x[0, 0, 0] = 1.0                      # node 0 (isolated) has a_src = 400: the graph's max
    x[0, 1:3] = torch.tensor([[-0.5, 1.0], [-0.6, 2.0]])
    _close(layer(x, adj, sparse=True), layer(x, adj, sparse=False))


@pytest.mark.parametrize('copies', [1, 3])
def test_row_and_tree_index_equal_full_layers_gathered(copies):
    torch.manual_seed(7)
    Ba, n, F_in = 4, 10, 8
    adj = _rand_adj(Ba, n, 0.3, 8)
    l1, l2 = gat.GATLayer(F_in, 4, 2), gat.GATLayer(8, 4, 2)
    x = torch.randn(copies * Ba, n, F_in, requires_grad=True)
    ei = gat.edge_index(adj, 1, 2, self_loops=False)
    nodes = torch.tensor([0, 3, 3, 17, 25, copies * Ba * n - 1])   # repeats are fine
    h1 = x + elu(l1(x, adj, edges=ei, tiled=True))
    full = h1 + elu(l2(h1, adj, edges=ei, tiled=True))
    want = full.reshape(-1, 8)[nodes]
    flat1 = h1.reshape(-1, 8)
    one = l2.attend(flat1.unsqueeze(0), gat.row_index(ei, nodes, copies))[0]
    _close(flat1[nodes] + elu(one), want)
    sources, first, second, own = gat.tree_index(ei, nodes, copies)
    xf = x.reshape(-1, F_in)
    h_s = xf[sources] + elu(l1.attend(xf.unsqueeze(0), first)[0])
    got = h_s[own] + elu(l2.attend(h_s.unsqueeze(0), second)[0])
    _close(got, want)
    params = [x] + list(l1.parameters()) + list(l2.parameters())
    for a, b in zip(_grads(got, params), _grads(want, params)):
        _close(a, b, 1e-4)


def _lr_adj(B, n, M, seed):
    g = torch.Generator().manual_seed(seed)
    lr = torch.eye(n + M, dtype=torch.bool).repeat(B, 1, 1)
    for b in range(B):
        for m in range(M):
            if torch.rand((), generator=g) < 0.7:
                lr[b, n + m, int(torch.randint(0, n, (), generator=g))] = True            # anchor -> mediator
                lr[b, :n, n + m] = torch.rand(n, generator=g) < 0.3                      # mediator -> drop set
    return lr


@pytest.mark.parametrize('flags', [{}, {'long_range': False}, {'bi_scale': False}])
@pytest.mark.parametrize('tiled', [False, True])
@pytest.mark.parametrize('density', [0.2, 0.6])     # 0.6: the local stack needs its whole input, the long-range one not
def test_encoder_query_equals_full_output_gathered(flags, tiled, density):
    torch.manual_seed(11)
    Ba, G, n, M, K = 150, 2, 12, 3, 3         # 300 graphs of 12 nodes: the edge-list path
    enc = BiScaleEncoder(EncoderConfig(in_dim=6, hidden=8, heads=2, **flags))
    if flags.get('bi_scale', True):
        assert enc.local.layers[0].auto_sparse(Ba * G, n)
    adj = _rand_adj(Ba, n, density, 12, self_loops=False)
    lr = _lr_adj(Ba, n, M, 13)
    x = torch.randn(Ba * G, n, 6, requires_grad=True)
    query = torch.randint(0, n, (Ba * G, K), generator=torch.Generator().manual_seed(14))
    full = gather_nodes(enc(x, adj, lr, tiled=tiled), query)
    got = enc(x, adj, lr, tiled=tiled, query=query)
    _close(got, full)
    params = [x] + [p for p in enc.parameters() if p.requires_grad]
    for a, b in zip(_grads(got, params), _grads(full, params)):
        _close(a, b, 1e-4)
    # the dense path (a small batch) gives the same rows
    a, r = adj[:1], lr[:1]                   # both graphs use adjacency 0 in either layout
    _close(enc(x[:2], a, r, tiled=tiled, query=query[:2]), gather_nodes(enc(x[:2], a, r, tiled=tiled), query[:2]))


def _actor_critic_inputs(B=30, N=3, n=12, M=2, A=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    team = torch.randn(B, n, 6, generator=g)
    selff = torch.randn(B, N, n, 3, generator=g)
    adj = _rand_adj(B, n, 0.25, seed + 1)
    lr = _lr_adj(B, n, M, seed + 2)
    pos = torch.randint(0, n, (B, N), generator=g)
    an = torch.randint(0, n, (B, N, A), generator=g)
    an[..., 0] = pos
    mask = torch.rand(B, N, A, generator=g) < 0.6
    mask[..., 0] = True
    t = torch.randint(0, 10, (B,), generator=g)
    return team, selff, adj, lr, an, mask, pos, t


def test_actor_equals_per_robot_reference():
    """Robots as tiled copies + encoder read at own/action nodes == each robot's graph encoded alone."""
    torch.manual_seed(0)
    team, selff, adj, lr, an, mask, pos, t = _actor_critic_inputs()
    B, N, n, _ = selff.shape
    A = an.shape[-1]
    actor = Actor(ActorConfig(f_team=6, f_self=3, num_robots=N, horizon=10,
                              encoder=EncoderConfig(hidden=8, heads=2)))
    got = actor(team, selff, adj, lr, an, mask, pos, t)
    tau = actor.time(t)
    ref = torch.empty(B, N, A)
    for i in range(N):
        x = torch.cat([team, selff[:, i], F.one_hot(torch.full((B, n), i), N).float()], -1)
        h = actor.encoder(x, adj, lr)                                            # [B, n, H]
        own = gather_nodes(h, pos[:, i:i + 1]).expand(-1, A, -1)
        act = gather_nodes(h, an[:, i])
        ref[:, i] = actor.head(torch.cat([own, act, tau.unsqueeze(1).expand(-1, A, -1)], -1)).squeeze(-1)
    ref = ref.masked_fill(~mask, float('-inf'))
    assert torch.equal(torch.isfinite(got), torch.isfinite(ref))
    _close(got[mask], ref[mask])


def test_critic_embedding_equals_full_encoding_gathered():
    torch.manual_seed(1)
    team, _, adj, lr, an, _, pos, t = _actor_critic_inputs(seed=3)
    B, N, A = an.shape
    critic = Critic(CriticConfig(f_team=6, num_robots=N, horizon=10, encoder=EncoderConfig(hidden=8, heads=2)))
    h_t, h_act, psi = critic.embed(team, adj, lr, pos, an, t)
    h = critic.encoder(team, adj, lr)
    _close(h_t, gather_nodes(h, pos))
    _close(h_act, gather_nodes(h, an.reshape(B, N * A)).view(B, N, A, -1))


def test_cached_edge_index_reuses_only_unchanged_adjacencies():
    adj = _rand_adj(5, 9, 0.3, 20)
    e1 = gat.cached_edge_index(adj, 2, 2, True)
    assert gat.cached_edge_index(adj, 2, 2, True) is e1                  # same tensor, unchanged
    assert gat.cached_edge_index(adj.clone(), 2, 2, True) is e1          # equal contents (small)
    assert gat.cached_edge_index(adj, 1, 2, True) is not e1              # other copy count
    adj[0, 0, 5] = ~adj[0, 0, 5]                                         # modified in place
    e2 = gat.cached_edge_index(adj, 2, 2, True)
    assert e2 is not e1 and e2.P == gat.edge_index(adj, 2, 2, True).P
    other = _rand_adj(5, 9, 0.3, 21)
    with torch.inference_mode():
        e3 = gat.cached_edge_index(other, 2, 2, True)
        assert gat.cached_edge_index(other, 2, 2, True) is e3
    assert gat.cached_edge_index(other, 2, 2, True) is not e3             # inference tensors stay in inference


def test_cached_rows_reuses_only_equal_queries():
    adj = _rand_adj(4, 9, 0.3, 22)
    ei = gat.edge_index(adj, 1, 2, True)
    nodes = torch.tensor([0, 5, 11, 30])
    t1 = gat.cached_rows(gat.tree_index, ei, nodes)
    assert gat.cached_rows(gat.tree_index, ei, nodes.clone()) is t1           # equal nodes, same index
    assert gat.cached_rows(gat.tree_index, ei, torch.tensor([0, 5, 11, 31])) is not t1
    assert gat.cached_rows(gat.row_index, ei, nodes) is not t1                # other function
    assert gat.cached_rows(gat.tree_index, gat.edge_index(adj, 1, 2, True), nodes) is not t1   # other index
    want = gat.tree_index(ei, nodes)
    assert all(torch.equal(a, b) for a, b in zip(t1[::3], want[::3]))


def test_learned_policy_runs_each_distinct_state_once_with_the_same_logits():
    from topo_map.loader import load_map
    from stage_planner.core.env import EnvConfig, SearchEnv
    from stage_planner.learning import learned_policy as lp
    from stage_planner.learning.models import build_models
    from stage_planner.learning.train_config import TrainConfig
    topo = load_map('simple_case')
    env = SearchEnv(topo, EnvConfig(batch_size=40, seed=0))
    torch.manual_seed(0)
    actor, _ = build_models(TrainConfig(team_distance=True), env.static)
    pol = lp.LearnedPolicy(actor, env.static)
    obs = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(4):
        first, inverse = lp.distinct_states(obs)
        assert len(first) < obs.B
        for name in ('status', 'positions', 'belief', 't', 'lr_adj', 'team_feat', 'self_feat', 'adj'):
            arr = getattr(obs, name)
            assert np.array_equal(arr, arr[first][inverse]), name       # a group = identical rows
        got = pol.logits(obs)
        ref = np.concatenate([pol._logits(lp.take_episodes(obs, np.array([b]))) for b in range(obs.B)])
        fin = np.isfinite(ref)
        assert np.array_equal(fin, np.isfinite(got)) and np.allclose(got[fin], ref[fin], atol=1e-5)
        obs, _, _, _ = env.step(pol.act(obs, rng, greedy=False))


def test_elu_matches_torch():
    x = torch.cat([torch.linspace(-20, 20, 4001), torch.tensor([0.0, -1e-8, 1e-8, float('inf'), -float('inf')])])
    x = x.double().requires_grad_(True)
    y = elu(x)
    _close(y[:-2], F.elu(x)[:-2], 1e-7)
    assert y[-2] == float('inf') and y[-1] == -1
    g, = torch.autograd.grad(y[:-2].sum(), x)
    g_ref, = torch.autograd.grad(F.elu(x)[:-2].sum(), x)
    _close(g, g_ref, 1e-7)
