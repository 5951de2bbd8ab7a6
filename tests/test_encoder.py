"""Bi-scale encoder: shapes, flags, permutation equivariance, mediator routing."""
import pytest
import torch

from stage_planner.learning.encoder import BiScaleEncoder, EncoderConfig, TimeEmbedding
from stage_planner.learning.gat import path_graph_adj


def _enc(**kw):
    torch.manual_seed(0)
    return BiScaleEncoder(EncoderConfig(in_dim=5, hidden=16, heads=4, **kw))


@pytest.mark.parametrize('flags', [{}, {'long_range': False}, {'bi_scale': False}])
def test_shapes(flags):
    n, M = 9, 2
    enc = _enc(**flags)
    out = enc(torch.randn(4, n, 5), path_graph_adj(n, 2), torch.eye(n + M, dtype=torch.bool).expand(2, -1, -1))
    assert out.shape == (4, n, 16)
    assert torch.isfinite(out).all()


def test_flags_change_modules():
    assert not hasattr(_enc(bi_scale=False), 'local')
    assert not hasattr(_enc(long_range=False), 'lr')
    assert hasattr(_enc(), 'gate')


def _lr_graph(n, M, anchor, drop):
    lr = torch.eye(n + M, dtype=torch.bool)
    lr[n, anchor] = True           # v_p -> d
    for v in drop:
        lr[v, n] = True            # d -> v
    return lr.unsqueeze(0)


@pytest.mark.parametrize('flags', [{}, {'long_range': False}, {'bi_scale': False}])
def test_permutation_equivariance(flags):
    n, M = 8, 1
    enc = _enc(**flags).eval()
    g = torch.Generator().manual_seed(2)
    x = torch.randn(1, n, 5, generator=g)
    adj = path_graph_adj(n)
    lr = _lr_graph(n, M, 0, [5, 6])
    perm = torch.randperm(n, generator=g)
    full = torch.cat([perm, torch.arange(n, n + M)])
    out = enc(x, adj, lr)
    out_p = enc(x[:, perm], adj[:, perm][:, :, perm], lr[:, full][:, :, full])
    assert torch.allclose(out[:, perm], out_p, atol=1e-5)


def test_mediator_routes_anchor_to_drop_set_only():
    """2-layer long-range GAT: v_p's input changes h_lr(v) for v in its drop set, nothing else."""
    n, M = 10, 2
    enc = _enc(k_hops=1)
    adj = torch.eye(n, dtype=torch.bool).unsqueeze(0)    # no local edges: isolate the long-range path
    lr = _lr_graph(n, M, anchor=0, drop=[6, 8])
    x = torch.randn(1, n, 5, requires_grad=True)
    w = torch.randn(16)
    _, parts = enc(x, adj, lr, return_parts=True)
    for v in range(n):
        gx, = torch.autograd.grad((parts['h_lr'][0, v] * w).sum(), x, retain_graph=True)
        influenced = gx[0, 0].abs().sum() > 0
        assert influenced == (v in (0, 6, 8)), v
    # the fused embedding of a drop-set node also depends on v_p
    out = enc(x, adj, lr)
    gx, = torch.autograd.grad((out[0, 6] * w).sum(), x)
    assert gx[0, 0].abs().sum() > 0
    assert gx[0, 3].abs().sum() == 0


def test_local_gat_receptive_field_is_k_hops():
    n = 8
    for k in (1, 2, 3):
        enc = _enc(k_hops=k, long_range=False)
        x = torch.randn(1, n, 5, requires_grad=True)
        adj = torch.eye(n, dtype=torch.bool)
        i = torch.arange(n - 1)
        adj[i, i + 1] = adj[i + 1, i] = True      # pure path 0-1-...-7
        out = enc(x, adj.unsqueeze(0), None)
        gx, = torch.autograd.grad((out[0, 0] * torch.randn(16)).sum(), x)
        reach = (gx[0].abs().sum(-1) > 0).nonzero().flatten().tolist()
        assert reach == list(range(k + 1))


def test_time_embedding():
    te = TimeEmbedding(8, horizon=20)
    out = te(torch.arange(21))
    assert out.shape == (21, 8)
    assert not torch.allclose(out[0], out[5])
