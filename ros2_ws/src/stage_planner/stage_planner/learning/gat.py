"""Masked multi-head graph attention layer (GAT, Velickovic et al. 2018) in plain torch.

Same maths as PyG ``GATConv`` (additive attention, LeakyReLU(0.2), softmax over the in-neighbours
of each destination node, heads concatenated or averaged), batched over a boolean adjacency
``adj[b, dst, src]``, with two paths that compute the same function (tested equal):

* dense: the ``[B, H, n, n]`` score tensor, a masked softmax and one batched matmul. Few, large
  ops: the fastest for small batches of small graphs (one decision of the planner node).
* edge list (:class:`EdgeIndex`): the nonzeros of ``adj`` as one CSR matrix over the whole batch,
  row ``(graph, dst node, head)``. The softmax runs over the CSR entries and the aggregation
  ``sum_src alpha * z_src`` is one sparse-dense matmul (``torch.sparse_csr_tensor @ z``), so the
  ``[E, H, C]`` message tensor of a gather / scatter formulation is never materialised; its
  backward (:class:`_EdgeSoftmaxAggregate`) is a matmul with the transposed CSR (w.r.t. z) and a
  sampled dense-dense product ``torch.sparse.sampled_addmm`` (w.r.t. the attention weights).
  The cost grows with the number of edges, not with n^2.

:meth:`GATLayer.auto_sparse` picks the edge list once the dense score tensor (``B n^2`` per head)
exceeds one graph of ``sparse_threshold = 200`` nodes: large graphs at inference, and the training
and evaluation batches (``python -m stage_planner.learning.gat --out results/gat_benchmark.md``
measures both paths).

Shapes:
    x:   ``[B, n, F_in]``  node features (B = number of graphs).
    adj: ``[B_a, n, n]`` bool, ``adj[b, dst, src]`` = edge src -> dst (include self loops if a
         node should attend to itself). ``B`` must be a multiple of ``B_a``: graph ``b`` uses
         adjacency ``b // (B // B_a)`` (lets all robots of one episode share one adjacency
         without copying it).
    out: ``[B, n, heads * out_ch]`` if ``concat`` else ``[B, n, out_ch]``. A node with no
         in-neighbour gets the bias only (zero message).
"""
from __future__ import annotations

import math
import time
import warnings
import weakref
from collections import OrderedDict
from dataclasses import dataclass

import torch
from torch import nn
import torch.nn.functional as F

NEG = -1e9   # finite "minus infinity": keeps softmax NaN-free for rows without neighbours
TINY = 1e-30  # a softmax denominator below this means the shifted logits underflowed (see _EdgeSoftmaxAggregate)


# --------------------------------------------------------------------------- edge-list structure
@dataclass(frozen=True)
class EdgeIndex:
    """CSR view of ``adj [B_a, n, n]`` for ``B = G * B_a`` graphs and ``H`` heads.

    Row ``r = (b * n + v) * H + h`` (graph b, destination node v, head h) holds the in-edges of v,
    sources ascending; the entry of source u has column ``(b * n + u) * H + h``, i.e. rows and columns
    both index the flattened ``[B, n, H]`` node-head grid. ``P`` = number of entries = H * G * nnz(adj).

    crow ``[R + 1]``, col ``[P]``, row ``[P]`` (row of each entry): the CSR of ``adj``;
    crow_t ``[R + 1]``, col_t ``[P]``: the CSR of its transpose (rows = sources), and
    perm_t ``[P]``: entry k of the transpose is entry ``perm_t[k]`` of ``adj``'s CSR.
    """

    B: int
    n: int
    H: int
    crow: torch.Tensor
    col: torch.Tensor
    row: torch.Tensor
    crow_t: torch.Tensor
    col_t: torch.Tensor
    perm_t: torch.Tensor

    @property
    def R(self) -> int:
        return self.B * self.n * self.H

    @property
    def P(self) -> int:
        return int(self.col.numel())


def _expand_rows(deg: torch.Tensor, G: int, H: int):
    """CSR rows of in-degrees ``deg [B_a, n]`` for G graph copies and H heads (rows ``(b, v, h)``,
    ``b = a * G + g``): ``(crow [R + 1], row [P] row of each entry, base [P] index of the entry's edge
    in the ``(adjacency, dst, src)``-sorted edge list)``."""
    Ba, n = deg.shape
    row_len = deg.view(Ba, 1, n, 1).expand(Ba, G, n, H).reshape(-1)
    R = row_len.numel()
    crow = torch.zeros(R + 1, dtype=torch.int64)
    torch.cumsum(row_len, 0, out=crow[1:])
    P = int(crow[-1])
    row = torch.repeat_interleave(torch.arange(R), row_len, output_size=P)
    d = deg.reshape(-1)
    start = (d.cumsum(0) - d).view(Ba, 1, n, 1).expand(Ba, G, n, H).reshape(-1)   # first edge of (a, v)
    base = torch.arange(P) + (start - crow[:-1]).index_select(0, row)
    return crow, row, base


def edge_index(adj: torch.Tensor, G: int = 1, H: int = 1, self_loops: bool = False) -> EdgeIndex:
    """:class:`EdgeIndex` of ``adj [B_a, n, n]`` (plus every node's self loop if ``self_loops``) for
    ``G`` graphs per adjacency and ``H`` heads.

    Built from the union of the B_a adjacencies (usually the map's edges): each adjacency is a mask
    over the union's edges, so only ``[B_a, E_union]`` arrays and prefix sums are needed, no sort.
    """
    with torch.no_grad():
        a = adj.bool()
        Ba, n, _ = a.shape
        union = a.any(0)
        if self_loops:
            union |= torch.eye(n, dtype=torch.bool, device=a.device)
        ud, us = union.nonzero(as_tuple=True)               # union edges sorted by (dst, src)
        present = a[:, ud, us]                              # [B_a, E_u]
        if self_loops:
            present |= (ud == us)
        # the edges: (adjacency, union edge) pairs sorted by (adjacency, dst, src)
        fa, fe = present.nonzero(as_tuple=True)
        deg = torch.zeros(Ba, n, dtype=torch.int64).index_add_(1, ud, present.long())
        crow, row, base = _expand_rows(deg, G, H)
        col = row + ((us - ud).index_select(0, fe) * H).index_select(0, base)
        # the transpose: union edges sorted by (src, dst), the same scheme with out-degrees
        order = torch.argsort(us * n + ud)
        ud_t, us_t = us[order], ud[order]                   # row (= src) and column (= dst) of the transpose
        present_t = present[:, order]
        ta, te = present_t.nonzero(as_tuple=True)
        deg_t = torch.zeros(Ba, n, dtype=torch.int64).index_add_(1, ud_t, present_t.long())
        crow_t, row_t, base_t = _expand_rows(deg_t, G, H)
        col_t = row_t + ((us_t - ud_t).index_select(0, te) * H).index_select(0, base_t)
        # entry of the transpose -> entry of adj's CSR: same row as col_t, rank of the source among
        # that row's entries = (edge's index in the sorted edge list) - (first edge of its dst)
        fidx = (present.reshape(-1).cumsum(0) - 1).view(Ba, -1)[ta, order[te]]
        d = deg.reshape(-1)
        rank = fidx - (d.cumsum(0) - d).index_select(0, ta * n + us_t.index_select(0, te))
        perm_t = crow.index_select(0, col_t) + rank.index_select(0, base_t)
    return EdgeIndex(B=Ba * G, n=n, H=H, crow=crow, col=col, row=row, crow_t=crow_t, col_t=col_t, perm_t=perm_t)


_CACHE: 'OrderedDict[tuple, tuple]' = OrderedDict()
_CACHE_SIZE = 6


def cached_edge_index(adj: torch.Tensor, G: int, H: int, self_loops: bool) -> EdgeIndex:
    """:func:`edge_index`, remembered for the last few adjacency tensors (the same ``adj`` object, not
    modified in place since): a training update runs the actor, the critic and the target critic
    over the same batch, and each stack of layers shares one structure."""
    if adj.is_inference() or adj.requires_grad:
        return edge_index(adj, G, H, self_loops)
    key = (id(adj), adj._version, tuple(adj.shape), G, H, self_loops)
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is adj:
        _CACHE.move_to_end(key)
        return hit[1]
    ei = edge_index(adj, G, H, self_loops)
    _CACHE[key] = (weakref.ref(adj), ei)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return ei


def _csr(crow: torch.Tensor, col: torch.Tensor, values: torch.Tensor, R: int) -> torch.Tensor:
    with warnings.catch_warnings():   # "sparse CSR support is in beta": the ops used here are tested
        warnings.simplefilter('ignore')
        return torch.sparse_csr_tensor(crow, col, values, (R, R))


class _EdgeSoftmaxAggregate(torch.autograd.Function):
    """``out[r] = sum_{p in row r} softmax_r(e)[p] * z[col[p]]`` for CSR-ordered logits ``e [P]`` and
    ``z [R, C]`` (rows of the flattened node-head grid, see :class:`EdgeIndex`) -> ``[R, C]``.

    ``shift [R]`` must bound every logit of its row from above (then exp never overflows); the exact
    row max is used instead if a row's shifted logits all underflow. The shift is a constant of the
    softmax (it cancels), so no gradient flows to it.
    """

    @staticmethod
    def forward(ctx, e, z, shift, ei: EdgeIndex):
        R = ei.R
        if ei.P == 0:
            ctx.empty = True
            return z.new_zeros(R, z.shape[1])
        ctx.empty = False
        w = torch.exp(e - shift.index_select(0, ei.row))
        den = torch.zeros(R, dtype=e.dtype).index_add_(0, ei.row, w).index_select(0, ei.row)
        if bool((den < TINY).any()):
            m = torch.full((R,), -math.inf, dtype=e.dtype).scatter_reduce_(0, ei.row, e, 'amax')
            w = torch.exp(e - m.index_select(0, ei.row))
            den = torch.zeros(R, dtype=e.dtype).index_add_(0, ei.row, w).index_select(0, ei.row)
        alpha = w / den
        out = _csr(ei.crow, ei.col, alpha, R) @ z
        ctx.save_for_backward(alpha, z)
        ctx.ei = ei
        return out

    @staticmethod
    def backward(ctx, g):
        if ctx.empty:
            return None, torch.zeros_like(g) if ctx.needs_input_grad[1] else None, None, None
        alpha, z = ctx.saved_tensors
        ei = ctx.ei
        g = g.contiguous()
        ge = gz = None
        if ctx.needs_input_grad[1]:      # dL/dz = A^T g
            gz = _csr(ei.crow_t, ei.col_t, alpha.index_select(0, ei.perm_t), ei.R) @ g
        if ctx.needs_input_grad[0]:      # dL/dalpha_p = <g[row p], z[col p]>, then the softmax backward
            ga = torch.sparse.sampled_addmm(_csr(ei.crow, ei.col, alpha, ei.R), g, z.t(), beta=0.0).values()
            t = alpha * ga
            s = torch.zeros(ei.R, dtype=t.dtype).index_add_(0, ei.row, t)
            ge = t - alpha * s.index_select(0, ei.row)
        return ge, gz, None, None


# --------------------------------------------------------------------------- layer
class GATLayer(nn.Module):
    """Multi-head masked GAT layer (dense path, automatic edge-list path for large batches)."""

    def __init__(self, in_dim: int, out_ch: int, heads: int = 4, concat: bool = True,
                 negative_slope: float = 0.2, bias: bool = True, sparse_threshold: int = 200):
        super().__init__()
        self.in_dim, self.out_ch, self.heads, self.concat = in_dim, out_ch, heads, concat
        self.negative_slope = negative_slope
        self.sparse_threshold = sparse_threshold
        self.lin = nn.Linear(in_dim, heads * out_ch, bias=False)
        self.att_src = nn.Parameter(torch.empty(heads, out_ch))
        self.att_dst = nn.Parameter(torch.empty(heads, out_ch))
        self.bias = nn.Parameter(torch.zeros(heads * out_ch if concat else out_ch)) if bias else None
        nn.init.xavier_uniform_(self.lin.weight)
        nn.init.xavier_uniform_(self.att_src)
        nn.init.xavier_uniform_(self.att_dst)

    def auto_sparse(self, B: int, n: int) -> bool:
        """The edge-list path once the dense score tensor (B n^2 per head) exceeds one graph of
        ``sparse_threshold`` nodes: large graphs at inference, and training / evaluation batches
        (measured in ``results/gat_benchmark.md``)."""
        return B * n * n > self.sparse_threshold ** 2

    @property
    def out_dim(self) -> int:
        return self.heads * self.out_ch if self.concat else self.out_ch

    def forward(self, x: torch.Tensor, adj: torch.Tensor, sparse: bool | None = None,
                edges: EdgeIndex | None = None) -> torch.Tensor:
        """``edges``: the :func:`edge_index` of ``adj`` for this batch and head count, built by the
        caller once for several layers (edge-list path only)."""
        B, n, _ = x.shape
        Ba = adj.shape[0]
        if B % Ba:
            raise ValueError(f'batch {B} is not a multiple of adjacency batch {Ba}')
        use_sparse = self.auto_sparse(B, n) if sparse is None else sparse
        if use_sparse:
            if edges is None:
                edges = edge_index(adj, B // Ba, self.heads)
            elif (edges.B, edges.n, edges.H) != (B, n, self.heads):
                raise ValueError(f'edges built for B={edges.B}, n={edges.n}, H={edges.H}; '
                                 f'layer input has B={B}, n={n}, H={self.heads}')
            out = self._edges(x, edges)                 # [B, n, H, C]
        else:
            out = self._dense(x, adj)
        H, C = self.heads, self.out_ch
        out = out.reshape(B, n, H * C) if self.concat else out.mean(dim=2)
        if self.bias is not None:
            out = out + self.bias
        return out

    def _dense(self, x, adj):
        B, n, _ = x.shape
        H, C = self.heads, self.out_ch
        z = self.lin(x).view(B, n, H, C)
        a_src = (z * self.att_src).sum(-1)          # [B, n, H]
        a_dst = (z * self.att_dst).sum(-1)          # [B, n, H]
        Ba = adj.shape[0]
        G = B // Ba
        # scores e[b, h, dst, src]
        e = a_dst.permute(0, 2, 1).unsqueeze(-1) + a_src.permute(0, 2, 1).unsqueeze(-2)
        e = F.leaky_relu(e, self.negative_slope).view(Ba, G, H, n, n)
        m = adj.view(Ba, 1, 1, n, n)
        e = e.masked_fill(~m, NEG)
        alpha = torch.softmax(e, dim=-1) * m        # exact zeros off the graph (and empty rows)
        alpha = alpha.view(B, H, n, n)
        return torch.matmul(alpha, z.permute(0, 2, 1, 3)).permute(0, 2, 1, 3)   # [B, n, H, C]

    def attention_weight(self) -> torch.Tensor:
        """``[2H, F_in]``: ``x @ W.T`` gives ``(a_src, a_dst)`` directly (each is linear in x: ``a = (x W_h^T) . att_h``)."""
        w = self.lin.weight.view(self.heads, self.out_ch, -1)
        return torch.cat([torch.einsum('hcf,hc->hf', w, self.att_src), torch.einsum('hcf,hc->hf', w, self.att_dst)])

    def _edges(self, x, ei: EdgeIndex):
        B, n, _ = x.shape
        H, C = self.heads, self.out_ch
        xf = x.reshape(B * n, -1)
        z = F.linear(xf, self.lin.weight)                           # [B n, H C]
        a = F.linear(xf, self.attention_weight())                   # [B n, 2H]
        a_src, a_dst = a[:, :H].reshape(-1), a[:, H:].reshape(-1)   # [B n H] node-head grid
        e = F.leaky_relu(a_dst.index_select(0, ei.row) + a_src.index_select(0, ei.col), self.negative_slope)
        with torch.no_grad():   # row shift: leaky_relu is increasing, so a_dst + max_u a_src bounds every logit
            top = a_src.view(B, n, H).amax(1, keepdim=True)
            shift = F.leaky_relu(a_dst.view(B, n, H) + top, self.negative_slope).reshape(-1)
        out = _EdgeSoftmaxAggregate.apply(e, z.view(B * n * H, C), shift, ei)
        return out.view(B, n, H, C)


def path_graph_adj(n: int, batch: int = 1) -> torch.Tensor:
    """``[batch, n, n]`` bool adjacency of a path 0-1-...-(n-1) plus a chord every 7 nodes and
    self loops (benchmark helper: degree ~3 like our maps)."""
    a = torch.eye(n, dtype=torch.bool)
    i = torch.arange(n - 1)
    a[i, i + 1] = True
    a[i + 1, i] = True
    j = torch.arange(0, max(n - 7, 0), 7)
    a[j, j + 7] = True
    a[j + 7, j] = True
    return a.unsqueeze(0).expand(batch, n, n).contiguous()


def benchmark(sizes=(17, 70, 500, 2000), reps: int = 20, in_dim: int = 32, out_ch: int = 8,
              heads: int = 4) -> list:
    """Median forward time (ms) of one layer per size for the dense and the sparse path (B=1)."""
    torch.manual_seed(0)
    rows = []
    with torch.no_grad():
        for n in sizes:
            adj = path_graph_adj(n)
            x = torch.randn(1, n, in_dim)
            layer = GATLayer(in_dim, out_ch, heads)
            res = {'n': n}
            for name, sp in (('dense', False), ('sparse', True)):
                if name == 'dense' and n > 2500:
                    continue
                layer(x, adj, sparse=sp)
                ts = []
                for _ in range(reps):
                    t0 = time.perf_counter()
                    layer(x, adj, sparse=sp)
                    ts.append((time.perf_counter() - t0) * 1e3)
                ts.sort()
                res[name] = ts[len(ts) // 2]
            res['auto'] = 'sparse' if n > layer.sparse_threshold else 'dense'
            rows.append(res)
    return rows


def benchmark_training_batch(cases=((17, 1280), (60, 1920), (60, 3840)), reps: int = 3, in_dim: int = 32,
                             out_ch: int = 8, heads: int = 4) -> list:
    """Best-of-``reps`` forward + backward time (ms) of one layer on a training-sized batch of B graphs
    of n nodes (B = rows of one update: e.g. 30 steps x 64 episodes on office), dense vs edge-list path,
    and which one ``auto_sparse`` picks."""
    torch.manual_seed(0)
    rows = []
    for n, B in cases:
        adj = path_graph_adj(n, B)
        x = torch.randn(B, n, in_dim, requires_grad=True)
        layer = GATLayer(in_dim, out_ch, heads)
        res = {'n': n, 'B': B}
        for name, sp in (('dense', False), ('sparse', True)):
            ts = []
            for _ in range(reps):
                t0 = time.perf_counter()
                layer(x, adj, sparse=sp).sum().backward()
                ts.append((time.perf_counter() - t0) * 1e3)
            res[name] = min(ts)
        res['auto'] = 'sparse' if layer.auto_sparse(B, n) else 'dense'
        rows.append(res)
    return rows


def main() -> None:
    import argparse
    ap = argparse.ArgumentParser(description='Benchmark the GAT layer (dense vs sparse path).')
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--out', default='')
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = benchmark()
    lines = ['| n | dense ms | sparse ms | auto path |', '|---|---|---|---|']
    for r in rows:
        lines.append(f"| {r['n']} | {r.get('dense', math.nan):.3f} | {r['sparse']:.3f} | {r['auto']} |")
    lines += ['', f'Training batches (forward + backward, best of 3, torch threads={args.threads}):', '',
              '| n | B (graphs) | dense ms | sparse ms | auto path |', '|---|---|---|---|---|']
    for r in benchmark_training_batch():
        lines.append(f"| {r['n']} | {r['B']} | {r['dense']:.0f} | {r['sparse']:.0f} | {r['auto']} |")
    text = '\n'.join(lines)
    print(text)
    if args.out:
        with open(args.out, 'w') as f:
            f.write(f'GAT layer forward, in=32, 4 heads x 8, B=1, torch threads={args.threads} '
                    f'(`python -m stage_planner.learning.gat --out {args.out}`)\n\n' + text + '\n')


if __name__ == '__main__':
    main()
