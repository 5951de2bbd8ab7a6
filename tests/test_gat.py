"""GAT layer: shapes, masking, dense == sparse path."""
import torch

from stage_planner.learning.gat import GATLayer, path_graph_adj


def _rand_adj(B, n, p=0.2, seed=0):
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(B, n, n, generator=g) < p
    return a | torch.eye(n, dtype=torch.bool)


def test_shapes_concat_and_mean():
    x = torch.randn(3, 10, 6)
    adj = _rand_adj(3, 10)
    assert GATLayer(6, 8, heads=4)(x, adj).shape == (3, 10, 32)
    assert GATLayer(6, 8, heads=4, concat=False)(x, adj).shape == (3, 10, 8)


def test_non_neighbours_have_no_influence():
    torch.manual_seed(0)
    layer = GATLayer(4, 4, heads=2)
    adj = path_graph_adj(6)            # 0-1-2-3-4-5 (+ self loops)
    x = torch.randn(1, 6, 4, requires_grad=True)
    layer(x, adj)[0, 0].sum().backward()
    g = x.grad[0].abs().sum(-1)
    assert g[0] > 0 and g[1] > 0
    assert torch.all(g[2:] == 0)


def test_empty_row_is_finite_and_bias_only():
    layer = GATLayer(4, 4, heads=2)
    adj = torch.zeros(1, 3, 3, dtype=torch.bool)
    adj[0, 0, 1] = True
    out = layer(torch.randn(1, 3, 4), adj)
    assert torch.isfinite(out).all()
    assert torch.allclose(out[0, 2], layer.bias)


def test_dense_equals_sparse_with_shared_adjacency():
    torch.manual_seed(1)
    layer = GATLayer(5, 3, heads=3)
    adj = _rand_adj(2, 12, seed=3)
    adj[1, 4] = False                   # a node without in-edges
    x = torch.randn(6, 12, 5)           # 3 graphs share each adjacency
    d = layer(x, adj, sparse=False)
    s = layer(x, adj, sparse=True)
    assert torch.allclose(d, s, atol=1e-5)
    # and graph 4 (adjacency 1) equals running it alone
    assert torch.allclose(layer(x[4:5], adj[1:2], sparse=False), d[4:5], atol=1e-6)


def test_auto_path_switches_above_threshold():
    layer = GATLayer(4, 4, heads=1, sparse_threshold=10)
    adj = path_graph_adj(30)
    x = torch.randn(1, 30, 4)
    assert torch.allclose(layer(x, adj), layer(x, adj, sparse=False), atol=1e-5)


def test_auto_path_counts_the_whole_batch():
    """Dense scores grow as B n^2: a training batch of a mid-size map takes the edge-list path."""
    layer = GATLayer(4, 4, heads=1, sparse_threshold=200)
    assert not layer.auto_sparse(1, 200) and layer.auto_sparse(1, 201)
    assert not layer.auto_sparse(64, 17) and layer.auto_sparse(1920, 60)
