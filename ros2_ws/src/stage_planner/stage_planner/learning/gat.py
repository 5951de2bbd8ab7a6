"""Masked multi-head graph attention layer (GAT, Velickovic et al. 2018) in plain torch.

Same maths as PyG ``GATConv`` (additive attention, LeakyReLU(0.2), softmax over the in-neighbours
of each destination node, heads concatenated or averaged), but batched over a *dense* boolean
adjacency ``adj[b, dst, src]``.

Why plain torch and not PyTorch Geometric: PyG is not installed (and may not be), and our graphs
are small (<= 2000 nodes); batched dense attention handles a whole rollout batch in a few large
tensor ops instead of per-graph scatter calls. Above ``sparse_threshold`` nodes the n^2 score
matrix becomes the cost, so the layer switches automatically to an edge-list path (scatter
softmax over the nonzeros of ``adj``) that computes the same function (tested equal).

Measured forward time of one layer (in 32, 4 heads x 8, B=1, 1 thread, this 2-core Xeon; written to
``results/gat_benchmark.md`` by ``python -m stage_planner.learning.gat --out ...``), median ms dense / sparse:
n=17: 0.16 / 0.24, n=70: 0.22 / 0.29, n=500: 5.7 / 0.64, n=2000: 182 / 4.8 on a quiet machine
(under load 7 from other jobs: 0.07/0.13, 0.14/0.17, 38/0.78, 622/35). A training batch is many
graphs at once, and there the edge-list path wins already at n = 60 (B = 1920 graphs, forward +
backward: 858 ms dense vs 327 ms edge list). Hence the automatic rule (:meth:`GATLayer.auto_sparse`):
the edge-list path once ``B * n^2`` exceeds one graph of ``sparse_threshold = 200`` nodes.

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

import torch
from torch import nn
import torch.nn.functional as F

NEG = -1e9   # finite "minus infinity": keeps softmax NaN-free for rows without neighbours


class GATLayer(nn.Module):
    """Multi-head masked GAT layer (dense path, automatic sparse path for large graphs)."""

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
        ``sparse_threshold`` nodes: large graphs at inference, and training batches of mid-size maps
        (measured in ``results/gat_benchmark.md``)."""
        return B * n * n > self.sparse_threshold ** 2

    @property
    def out_dim(self) -> int:
        return self.heads * self.out_ch if self.concat else self.out_ch

    def forward(self, x: torch.Tensor, adj: torch.Tensor, sparse: bool | None = None,
                edges: tuple | None = None) -> torch.Tensor:
        """``edges``: optional ``adj.nonzero(as_tuple=True)`` cached by the caller (sparse path)."""
        B, n, _ = x.shape
        Ba = adj.shape[0]
        if B % Ba:
            raise ValueError(f'batch {B} is not a multiple of adjacency batch {Ba}')
        H, C = self.heads, self.out_ch
        z = self.lin(x).view(B, n, H, C)
        a_src = (z * self.att_src).sum(-1)          # [B, n, H]
        a_dst = (z * self.att_dst).sum(-1)          # [B, n, H]
        use_sparse = self.auto_sparse(B, n) if sparse is None else sparse
        if use_sparse:
            out = self._sparse(z, a_src, a_dst, adj, edges)
        else:
            out = self._dense(z, a_src, a_dst, adj)   # [B, n, H, C]
        out = out.reshape(B, n, H * C) if self.concat else out.mean(dim=2)
        if self.bias is not None:
            out = out + self.bias
        return out

    def _dense(self, z, a_src, a_dst, adj):
        B, n, H, C = z.shape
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

    def _sparse(self, z, a_src, a_dst, adj, edges=None):
        B, n, H, C = z.shape
        Ba = adj.shape[0]
        G = B // Ba
        ab, dst, src = adj.nonzero(as_tuple=True) if edges is None else edges   # edges of the Ba adjacencies
        # replicate the edge list for the G graphs that share each adjacency
        g = torch.arange(G, device=z.device)
        gb = (ab.unsqueeze(0) * G + g.unsqueeze(1)).reshape(-1)    # graph index per edge copy
        dst = dst.repeat(G)
        src = src.repeat(G)
        gdst = gb * n + dst                                        # flat node index
        gsrc = gb * n + src
        zf = z.reshape(B * n, H, C)
        e = F.leaky_relu(a_dst.reshape(B * n, H)[gdst] + a_src.reshape(B * n, H)[gsrc],
                         self.negative_slope)                      # [E, H]
        emax = torch.full((B * n, H), NEG, dtype=e.dtype, device=e.device)
        emax = emax.scatter_reduce(0, gdst.unsqueeze(1).expand_as(e), e, reduce='amax',
                                   include_self=True)
        w = torch.exp(e - emax[gdst])
        den = torch.zeros(B * n, H, dtype=e.dtype, device=e.device).index_add_(0, gdst, w)
        alpha = w / den[gdst].clamp_min(1e-30)
        out = torch.zeros(B * n, H, C, dtype=z.dtype, device=z.device)
        out.index_add_(0, gdst, alpha.unsqueeze(-1) * zf[gsrc])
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
