"""Masked multi-head graph attention layer (GAT, Velickovic et al. 2018) in plain torch.

Same maths as PyG ``GATConv`` (additive attention, LeakyReLU(0.2), softmax over the in-neighbours
of each destination node, heads concatenated or averaged), batched over a boolean adjacency
``adj[b, dst, src]``, with two paths that compute the same function (tested equal):

* dense: the ``[B, H, n, n]`` score tensor, a masked softmax and one batched matmul. Few, large
  ops: the fastest for small batches of small graphs (one decision of the planner node).
* edge list (:class:`EdgeIndex`): the nonzeros of ``adj`` as one CSR matrix over the batch, rows
  and columns on the node-head grid. The softmax runs over the CSR entries and the aggregation
  ``sum_src alpha * z_src`` is one sparse-dense matmul, so the ``[E, H, C]`` message tensor of a
  gather / scatter formulation is never materialised; its backward (:class:`_EdgeAttention`) is
  a matmul with the transposed CSR (w.r.t. z) and a sampled dense-dense product
  ``torch.sparse.sampled_addmm`` (w.r.t. the attention weights). The cost grows with the number
  of edges, not with n^2. Indices for a few output nodes only (:func:`row_index`,
  :func:`tree_index`) let a caller that reads a handful of nodes per graph (the actor and the
  critic) compute the last layers only where they are read.

:meth:`GATLayer.auto_sparse` picks the edge list once the dense score tensor (``B n^2`` per head)
exceeds one graph of ``sparse_threshold = 200`` nodes: large graphs at inference, and the training
and evaluation batches (``scripts/bench_gat.py`` measures both paths).

Shapes:
    x:   ``[B, n, F_in]``  node features (B = number of graphs).
    adj: ``[B_a, n, n]`` bool, ``adj[b, dst, src]`` = edge src -> dst (include self loops if a
         node should attend to itself). ``B`` must be a multiple of ``B_a``: graph ``b`` uses
         adjacency ``b // (B // B_a)``, or ``b % B_a`` with ``tiled=True`` (lets all robots of one
         episode share one adjacency without copying it).
    out: ``[B, n, heads * out_ch]`` if ``concat`` else ``[B, n, out_ch]``. A node with no
         in-neighbour gets the bias only (zero message).
"""
from __future__ import annotations

import math
import threading
import time
import warnings
import weakref
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
import torch.nn.functional as F

NEG = -1e9   # finite "minus infinity": keeps softmax NaN-free for rows without neighbours
TINY = 1e-30  # a softmax denominator below this means the shifted logits underflowed (see _EdgeAttention)


# --------------------------------------------------------------------------- edge-list structure
@dataclass(frozen=True)
class EdgeIndex:
    """The attention pattern of one GAT layer as a CSR matrix from an input node-head grid (columns)
    to output node-head rows, shared by all heads: row ``u * H + h`` holds the in-edges of output
    node u for head h, column ``v * H + h`` is input node v. ``P`` = number of entries.

    * full (:func:`edge_index`): input and output are the ``graphs * n`` nodes of a batch of graphs
      (``rows == cols``), with the transposed CSR for the backward: crow_t ``[rows + 1]``,
      col_t ``[P]``, and perm_t ``[P]`` (entry k of the transpose is entry ``perm_t[k]`` here);
    * rows of a full index (:func:`row_index`, :func:`tree_index`): a list of output nodes (the
      only nodes a caller reads, and what they need), ``src_row [rows]`` = the input row of each
      output row's own node, ``dst [P]`` = ``src_row[row]``; no transpose (few rows).

    crow ``[rows + 1]``, col ``[P]``, row ``[P]`` (row of each entry); int32. ``inputs [cols / H]``
    (rows indices only): the input nodes the index reads, in the caller's input grid; columns and
    ``dst`` then number those nodes only (:meth:`GATLayer.attend` projects just them).
    """

    H: int
    rows: int
    cols: int
    crow: torch.Tensor
    col: torch.Tensor
    row: torch.Tensor
    src_row: torch.Tensor | None = None
    dst: torch.Tensor | None = None
    crow_t: torch.Tensor | None = None
    col_t: torch.Tensor | None = None
    perm_t: torch.Tensor | None = None
    graphs: int = 0
    n: int = 0
    inputs: torch.Tensor | None = None
    memo: dict = field(default_factory=dict, repr=False, compare=False)   # transpose() of a rows index

    @property
    def P(self) -> int:
        return int(self.col.numel())

    @property
    def full(self) -> bool:
        return self.src_row is None

    def transpose(self):
        """``(crow_t [cols + 1], col_t [P], perm_t [P])``: the CSR of the transpose (entry k of it is
        entry ``perm_t[k]`` here). Built with the full index; for a rows index on first use (the
        backward w.r.t. the input features), then kept: a scatter of the ``[P, C]`` messages would
        cost far more than this one sort."""
        if self.crow_t is not None:
            return self.crow_t, self.col_t, self.perm_t
        if 't' not in self.memo:
            with torch.no_grad():
                order = torch.argsort(self.col, stable=True)
                crow_t = torch.zeros(self.cols + 1, dtype=IDX)
                torch.cumsum(torch.bincount(self.col, minlength=self.cols), 0, dtype=IDX, out=crow_t[1:])
                self.memo['t'] = (crow_t, self.row.index_select(0, order), order.to(IDX))
        return self.memo['t']


IDX = torch.int32   # index dtype of the CSR arrays (MKL's sparse kernels take int32 without a conversion)


def _expand_rows(deg: torch.Tensor, G: int, H: int):
    """CSR rows of in-degrees ``deg [B_a, n]`` for G graph copies and H heads (rows ``(b, v, h)``,
    ``b = a * G + g``): ``(crow [R + 1], row [P] row of each entry, base [P] index of the entry's edge
    in the ``(adjacency, dst, src)``-sorted edge list)``."""
    Ba, n = deg.shape
    row_len = deg.view(Ba, 1, n, 1).expand(Ba, G, n, H).reshape(-1)
    R = row_len.numel()
    crow = torch.zeros(R + 1, dtype=IDX)
    torch.cumsum(row_len, 0, dtype=IDX, out=crow[1:])
    P = int(crow[-1])
    row = torch.repeat_interleave(torch.arange(R, dtype=IDX), row_len, output_size=P)
    d = deg.reshape(-1)
    start = (d.cumsum(0, dtype=IDX) - d).view(Ba, 1, n, 1).expand(Ba, G, n, H).reshape(-1)   # first edge of (a, v)
    base = torch.arange(P, dtype=IDX) + (start - crow[:-1]).index_select(0, row)
    return crow, row, base


def edge_index(adj: torch.Tensor, G: int = 1, H: int = 1, self_loops: bool = False) -> EdgeIndex:
    """:class:`EdgeIndex` of ``adj [B_a, n, n]`` (plus every node's self loop if ``self_loops``) for
    ``G`` graphs per adjacency and ``H`` heads.

    A batch of revealed graphs G_t holds few distinct graphs (they differ in the statuses of a few
    vulnerable edges only), so each distinct adjacency is indexed once (:func:`_index_graphs`) and
    the batch's index is assembled from those by offsets (:func:`_repeat_graphs`).
    """
    with torch.no_grad():
        Ba, n = adj.shape[0], adj.shape[-1]
        if Ba * n < _DEDUP_MIN_ROWS:
            return _index_graphs(adj, G, H, self_loops)
        rep, inv = _distinct_graphs(adj)
        if rep.numel() == Ba:
            return _index_graphs(adj, G, H, self_loops)
        return _repeat_graphs(_index_graphs(adj.index_select(0, rep), 1, H, self_loops),
                              inv.repeat_interleave(G), n, H)


_DEDUP_MIN_ROWS = 2048   # below this many (graph, node) rows a direct build is cheaper than finding the distinct graphs


def _distinct_graphs(adj: torch.Tensor):
    """``(rep [U], inv [B_a])``: one batch index per distinct adjacency of ``adj [B_a, n, n]`` and the
    distinct graph of every adjacency (``adj[b] == adj[rep[inv[b]]]``)."""
    bits = np.packbits(adj.bool().reshape(adj.shape[0], -1).numpy(), axis=1)
    rows = bits.view(np.dtype((np.void, bits.shape[1])))    # one opaque key per graph: a 1-d unique is a plain sort
    _, rep, inv = np.unique(rows, return_index=True, return_inverse=True)
    return torch.from_numpy(rep), torch.from_numpy(inv.reshape(-1)).to(IDX)


def _repeat_graphs(one: EdgeIndex, seq: torch.Tensor, n: int, H: int) -> EdgeIndex:
    """The full index of graphs ``seq [K]`` (graph j is graph ``seq[j]`` of ``one``, a full index of U
    graphs of n nodes, one copy each): graph j's entries are its source graph's, rows and columns
    moved by ``(j - seq[j]) n H``; in both CSR orders a graph's entries are one contiguous run."""
    K, nH = seq.numel(), n * H
    U = one.graphs
    first = one.crow[::nH]                                   # [U + 1] first entry of each graph
    count = first[1:] - first[:-1]
    P = int(count.index_select(0, seq).sum())
    if max(K * nH, P) >= 2 ** 31:
        raise ValueError(f'edge_index: {K} graphs of {n} nodes x {H} heads overflow int32 indices')
    crow_g, graph, entry = _gather_rows(count.index_select(0, seq), first[:-1].index_select(0, seq))
    move = ((torch.arange(K, dtype=IDX) - seq) * nH).index_select(0, graph)
    perm_move = (crow_g[:-1] - first[:-1].index_select(0, seq)).index_select(0, graph)

    def crow_of(c):
        rows = (c[1:] - c[:-1]).view(U, nH).index_select(0, seq).reshape(-1)
        out = torch.zeros(K * nH + 1, dtype=IDX)
        torch.cumsum(rows, 0, dtype=IDX, out=out[1:])
        return out
    return EdgeIndex(H=H, rows=K * nH, cols=K * nH, crow=crow_of(one.crow), col=one.col.index_select(0, entry) + move,
                     row=one.row.index_select(0, entry) + move, crow_t=crow_of(one.crow_t),
                     col_t=one.col_t.index_select(0, entry) + move,
                     perm_t=one.perm_t.index_select(0, entry) + perm_move, graphs=K, n=n)


def _index_graphs(adj: torch.Tensor, G: int, H: int, self_loops: bool) -> EdgeIndex:
    """:func:`edge_index` of every adjacency as given. Built from the union of the B_a adjacencies
    (usually the map's edges): each adjacency is a mask over the union's edges, so only
    ``[B_a, E_union]`` arrays and prefix sums are needed, no sort."""
    with torch.no_grad():
        a = adj.bool()
        Ba, n, _ = a.shape
        union = a.any(0)
        if self_loops:
            union |= torch.eye(n, dtype=torch.bool, device=a.device)
        ud, us = (t.to(IDX) for t in union.nonzero(as_tuple=True))   # union edges sorted by (dst, src)
        present = a[:, ud, us]                              # [B_a, E_u]
        if self_loops:
            present |= (ud == us)
        # the edges: (adjacency, union edge) pairs sorted by (adjacency, dst, src)
        fe = present.nonzero(as_tuple=True)[1]
        p32 = present.to(IDX)
        deg = torch.zeros(Ba, n, dtype=IDX).index_add_(1, ud, p32)
        if max(Ba * G * n, fe.numel() * G) * H >= 2 ** 31:
            raise ValueError(f'edge_index: {Ba * G} graphs of {n} nodes x {H} heads overflow int32 indices')
        crow, row, base = _expand_rows(deg, G, H)
        col = row + ((us - ud).index_select(0, fe) * H).index_select(0, base)
        # the transpose: union edges sorted by (src, dst), the same scheme with out-degrees
        order = torch.argsort(us * n + ud)
        ud_t, us_t = us[order], ud[order]                   # row (= src) and column (= dst) of the transpose
        present_t = present[:, order]
        ta, te = present_t.nonzero(as_tuple=True)
        deg_t = torch.zeros(Ba, n, dtype=IDX).index_add_(1, ud_t, p32[:, order])
        crow_t, row_t, base_t = _expand_rows(deg_t, G, H)
        col_t = row_t + ((us_t - ud_t).index_select(0, te) * H).index_select(0, base_t)
        # entry of the transpose -> entry of adj's CSR: same row as col_t, rank of the source among
        # that row's entries = (edge's index in the sorted edge list) - (first edge of its dst)
        fidx = (p32.reshape(-1).cumsum(0, dtype=IDX) - 1).view(Ba, -1)[ta, order[te]]
        d = deg.reshape(-1)
        rank = fidx - (d.cumsum(0, dtype=IDX) - d).index_select(0, ta.to(IDX) * n + us_t.index_select(0, te))
        perm_t = crow.index_select(0, col_t) + rank.index_select(0, base_t)
    R = Ba * G * n * H
    return EdgeIndex(H=H, rows=R, cols=R, crow=crow, col=col, row=row, crow_t=crow_t, col_t=col_t,
                     perm_t=perm_t, graphs=Ba * G, n=n)


def _rows_of(ei: EdgeIndex, nodes: torch.Tensor):
    """Rows of the full index ``ei`` for ``nodes [U]``, node ids of a grid of T tiled copies of ei's
    input (node ``t * graphs * n + i`` is node i of copy t): ``(base [U, H] row of ei, tile [U]
    column offset, start [U, H], length [U, H])``."""
    per = ei.graphs * ei.n
    t = torch.div(nodes, per, rounding_mode='floor')
    base = ((nodes - t * per) * ei.H).unsqueeze(1) + torch.arange(ei.H, dtype=IDX)
    start = ei.crow.index_select(0, base.reshape(-1)).view(base.shape)
    length = ei.crow.index_select(0, base.reshape(-1) + 1).view(base.shape) - start
    return base, t * ei.cols, start, length


def _gather_rows(length: torch.Tensor, start: torch.Tensor):
    """CSR of rows with ``length [R]`` entries copied from ``start [R]`` on: ``(crow, row, entry)``."""
    R = length.numel()
    crow = torch.zeros(R + 1, dtype=IDX)
    torch.cumsum(length, 0, dtype=IDX, out=crow[1:])
    P = int(crow[-1])
    row = torch.repeat_interleave(torch.arange(R, dtype=IDX), length, output_size=P)
    entry = torch.arange(P, dtype=IDX) + (start - crow[:-1]).index_select(0, row)
    return crow, row, entry


def row_index(ei: EdgeIndex, nodes: torch.Tensor, copies: int = 1) -> EdgeIndex:
    """The rows of the full index ``ei`` for output ``nodes [U]`` (node ids of ``copies`` tiled
    copies of ei's input grid, see :func:`_rows_of`), reading only the input nodes it needs
    (``inputs``: the in-neighbours and the output nodes themselves)."""
    with torch.no_grad():
        nodes = nodes.to(IDX)
        H = ei.H
        base, tile, start, length = _rows_of(ei, nodes)
        crow, row, entry = _gather_rows(length.reshape(-1), start.reshape(-1))
        col = ei.col.index_select(0, entry) + tile.repeat_interleave(H).index_select(0, row)
        # number the input nodes read (sources and the output nodes' own rows) compactly
        src_node = torch.div(col, H, rounding_mode='floor')
        used = torch.zeros(copies * ei.cols // H, dtype=torch.bool)
        used[src_node.long()] = True
        used[nodes.long()] = True
        inputs = used.nonzero().squeeze(1).to(IDX)
        slot = torch.empty(used.numel(), dtype=IDX)
        slot[inputs.long()] = torch.arange(inputs.numel(), dtype=IDX)
        col = slot.index_select(0, src_node) * H + (col - src_node * H)
        src_row = ((slot.index_select(0, nodes) * H).unsqueeze(1) + torch.arange(H, dtype=IDX)).reshape(-1)
    return EdgeIndex(H=H, rows=src_row.numel(), cols=inputs.numel() * H, crow=crow, col=col, row=row,
                     src_row=src_row, dst=src_row.index_select(0, row), inputs=inputs)


def tree_index(ei: EdgeIndex, nodes: torch.Tensor, copies: int = 1):
    """Two layers at output ``nodes [U]`` (ids as in :func:`row_index`) computed on the nodes they
    read only: ``(sources [S], first, second, own [U])`` with ``sources`` the in-neighbours of each
    output node in CSR order (repeats included, so row u's entries are consecutive), ``first`` the
    :func:`row_index` of ``sources`` (the first layer at those nodes) and ``second`` an index from
    that ``[S]`` grid to the U outputs; ``own[u]`` = the position of u itself among ``sources``.
    None if some output node has no self loop (its own first-layer state would be missing)."""
    with torch.no_grad():
        nodes = nodes.to(IDX)
        H = ei.H
        base, tile, start, length = _rows_of(ei, nodes)
        deg = length[:, 0]                                          # in-degree (head 0 rows)
        crow1, seg, entry = _gather_rows(deg, start[:, 0])
        sources = torch.div(ei.col.index_select(0, entry), H, rounding_mode='floor') + \
            torch.div(tile, H, rounding_mode='floor').index_select(0, seg)
        own = (sources == nodes.index_select(0, seg)).nonzero().squeeze(1).to(IDX)
        if own.numel() != nodes.numel():
            return None
        first = row_index(ei, sources, copies)
        s_start = crow1[:-1]
        crow2, row2, j = _gather_rows(deg.repeat_interleave(H), torch.zeros(nodes.numel() * H, dtype=IDX))
        u2 = torch.div(row2, H, rounding_mode='floor')
        h2 = row2 - u2 * H
        col2 = (s_start.index_select(0, u2) + j) * H + h2
        src_row = ((own * H).unsqueeze(1) + torch.arange(H, dtype=IDX)).reshape(-1)
        second = EdgeIndex(H=H, rows=nodes.numel() * H, cols=sources.numel() * H, crow=crow2, col=col2, row=row2,
                           src_row=src_row, dst=src_row.index_select(0, row2))
    return sources, first, second, own


class _Recent:
    """The last ``size`` (key, value) pairs, the most recently used first (thread safe)."""

    MISS = object()

    def __init__(self, size: int):
        self.size, self.items, self.lock = size, [], threading.Lock()

    def find(self, match):
        """The value of the first key with ``match(key)`` (moved to the front), else ``MISS``."""
        with self.lock:
            for i, (key, value) in enumerate(self.items):
                if match(key):
                    self.items.insert(0, self.items.pop(i))
                    return value
        return self.MISS

    def put(self, key, value) -> None:
        with self.lock:
            self.items.insert(0, (key, value))
            del self.items[self.size:]


_EDGES = _Recent(6)     # keys: (meta, built under inference_mode, weakref to adj, adj._version, copy of adj)
_ROWS = _Recent(6)      # keys: (function, EdgeIndex, copies, built under inference_mode, copy of nodes)
_COMPARE_MAX = 1 << 22     # compare contents (not only identity) of adjacencies up to this many entries


def cached_edge_index(adj: torch.Tensor, G: int, H: int, self_loops: bool) -> EdgeIndex:
    """:func:`edge_index`, remembered for the last few adjacencies. A hit is the same tensor object,
    unmodified since (a training update runs the actor, the critic and the target critic over one
    batch), or, for small adjacencies, equal contents (G_t changes only on reveals, so consecutive
    steps of a rollout or an evaluation mostly have the same graphs). A structure built under
    ``torch.inference_mode`` (inference tensors) is only reused there."""
    inference = torch.is_inference_mode_enabled()
    meta = (tuple(adj.shape), adj.dtype, G, H, self_loops)
    tracked = not adj.is_inference()
    small = adj.numel() <= _COMPARE_MAX

    def match(key):
        m, built_inference, ref, version, copy = key
        if m != meta or (built_inference and not inference):
            return False
        return (tracked and ref() is adj and version == adj._version) or \
            (small and copy is not None and torch.equal(copy, adj))
    ei = _EDGES.find(match)
    if ei is _Recent.MISS:
        ei = edge_index(adj, G, H, self_loops)
        _EDGES.put((meta, inference, weakref.ref(adj), adj._version if tracked else None,
                    adj.detach().clone() if small else None), ei)
    return ei


def cached_rows(fn, ei: EdgeIndex, nodes: torch.Tensor, copies: int = 1):
    """``fn(ei, nodes, copies)`` for ``fn`` :func:`row_index` or :func:`tree_index`, remembered for
    the last few calls (the critic, its target and the counterfactual baseline read the same nodes
    of one batch); inference-mode results are only reused there, as in :func:`cached_edge_index`."""
    inference = torch.is_inference_mode_enabled()

    def match(key):
        f, e, c, built_inference, known = key
        return f is fn and e is ei and c == copies and not (built_inference and not inference) \
            and known.shape == nodes.shape and torch.equal(known, nodes)
    out = _ROWS.find(match)
    if out is _Recent.MISS:
        out = fn(ei, nodes, copies)
        _ROWS.put((fn, ei, copies, inference, nodes.detach().clone()), out)
    return out


def _csr(crow: torch.Tensor, col: torch.Tensor, values: torch.Tensor, R: int, cols: int | None = None) -> torch.Tensor:
    with warnings.catch_warnings():   # "sparse CSR support is in beta": the ops used here are tested
        warnings.simplefilter('ignore')
        return torch.sparse_csr_tensor(crow, col, values, (R, R if cols is None else cols))


def _spmm(A: torch.Tensor, z: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """``out = A @ z`` for CSR ``A``, written straight into ``out`` (``beta=0``): the default path
    zero-fills a result and copies it."""
    return torch.addmm(out, A, z, beta=0.0, out=out)


class _EdgeAttention(torch.autograd.Function):
    """Attention and aggregation of one GAT layer over an :class:`EdgeIndex`, for G copies of its
    input grid (the robots of one episode share one index):

        e_p = LeakyReLU(a_dst[dst_p] + a_src[col_p]),   out[r] = sum_{p in row r} softmax_r(e)_p z[col_p]

    ``a_src, a_dst [G, cols]``, ``z [G, cols, C]`` -> ``[G, rows, C]``. On a full index the softmax is
    shifted by an upper bound of each row's logits (``leaky(a_dst + max_u a_src)`` over the row's
    graph: LeakyReLU is increasing), so exp never overflows; if a row's shifted logits all
    underflow, and on the other indices, the exact row max is used. The aggregation is one CSR
    matmul per copy; its backward is a matmul with the transposed CSR (w.r.t. z) and
    ``sampled_addmm`` (w.r.t. the weights). Index ops run on dim 0 (``index_add_`` on another dim
    falls back to a generic, much slower CPU kernel).
    """

    @staticmethod
    def forward(ctx, a_src, a_dst, z, ei: EdgeIndex, slope: float):
        G, C = z.shape[0], z.shape[2]
        R, P, H = ei.rows, ei.P, ei.H
        ctx.ei, ctx.slope = ei, slope
        out = z.new_empty(G, R, C)
        if P == 0:
            ctx.empty = True
            return out.zero_()
        ctx.empty = False
        dst = ei.row if ei.dst is None else ei.dst
        alpha = z.new_empty(G, P)
        pos = torch.empty(G, P, dtype=torch.bool)
        for g in range(G):
            s = a_dst[g].index_select(0, dst) + a_src[g].index_select(0, ei.col)
            torch.gt(s, 0, out=pos[g])
            e = F.leaky_relu(s, slope)
            w = None
            if ei.graphs:
                top = a_src[g].view(ei.graphs, ei.n, H).amax(1, keepdim=True)            # [graphs, 1, H]
                shift = F.leaky_relu(a_dst[g].view(ei.graphs, ei.n, H) + top, slope).reshape(-1)
                w = torch.exp(e - shift.index_select(0, ei.row))
                den = torch.zeros(R, dtype=w.dtype).index_add_(0, ei.row, w).index_select(0, ei.row)
            if w is None or bool((den < TINY).any()):
                m = torch.full((R,), -math.inf, dtype=e.dtype).scatter_reduce_(0, ei.row.long(), e, 'amax')
                w = torch.exp(e - m.index_select(0, ei.row))
                den = torch.zeros(R, dtype=w.dtype).index_add_(0, ei.row, w).index_select(0, ei.row)
            torch.div(w, den, out=alpha[g])
            _spmm(_csr(ei.crow, ei.col, alpha[g], R, ei.cols), z[g], out[g])
        ctx.save_for_backward(alpha, pos, z)
        return out

    @staticmethod
    def backward(ctx, g_out):
        ei = ctx.ei
        need_src, need_dst, need_z = ctx.needs_input_grad[:3]
        if ctx.empty:
            zg = torch.zeros(g_out.shape[0], ei.cols, dtype=g_out.dtype)
            return (zg if need_src else None, zg if need_dst else None,
                    torch.zeros(g_out.shape[0], ei.cols, g_out.shape[2], dtype=g_out.dtype) if need_z else None,
                    None, None)
        alpha, pos, z = ctx.saved_tensors
        G, C = z.shape[0], z.shape[2]
        g_out = g_out.contiguous()
        dst = ei.row if ei.dst is None else ei.dst
        gsrc = torch.zeros(G, ei.cols, dtype=z.dtype) if need_src else None
        gdst = torch.zeros(G, ei.cols, dtype=z.dtype) if need_dst else None
        gz = z.new_empty(G, ei.cols, C) if need_z else None
        crow_t, col_t, perm_t = ei.transpose() if need_z else (None, None, None)
        for g in range(G):
            if need_z:                    # dL/dz = A^T g (a row of A^T without entries is written as 0)
                _spmm(_csr(crow_t, col_t, alpha[g].index_select(0, perm_t), ei.cols, ei.rows), g_out[g], gz[g])
            if need_src or need_dst:      # dL/dalpha_p = <g[row p], z[col p]>, softmax and LeakyReLU backward
                ga = torch.sparse.sampled_addmm(_csr(ei.crow, ei.col, alpha[g], ei.rows, ei.cols), g_out[g],
                                                z[g].t(), beta=0.0).values()
                t = alpha[g] * ga
                srow = torch.zeros(ei.rows, dtype=t.dtype).index_add_(0, ei.row, t)
                ge = t.sub_(alpha[g] * srow.index_select(0, ei.row))
                gs = torch.where(pos[g], ge, ge * ctx.slope)
                if need_dst:
                    gdst[g].index_add_(0, dst, gs)
                if need_src:
                    gsrc[g].index_add_(0, ei.col, gs)
        return gsrc, gdst, gz, None, None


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
        (``scripts/bench_gat.py`` compares the two paths)."""
        return B * n * n > self.sparse_threshold ** 2

    def forward(self, x: torch.Tensor, adj: torch.Tensor, sparse: bool | None = None,
                edges: EdgeIndex | None = None, tiled: bool = False) -> torch.Tensor:
        """``tiled``: graph b uses adjacency ``b % B_a`` (the adjacency batch repeated ``B // B_a``
        times) instead of ``b // (B // B_a)``. ``edges``: the full :func:`edge_index` of ``adj`` for
        this head count (edge-list path), built by the caller once for several layers; with
        ``tiled`` it may cover the B_a graphs of one copy."""
        B, n, _ = x.shape
        Ba = adj.shape[0]
        if B % Ba:
            raise ValueError(f'batch {B} is not a multiple of adjacency batch {Ba}')
        use_sparse = (self.auto_sparse(B, n) if sparse is None else sparse) or edges is not None
        if not use_sparse:
            out = self._dense(x, adj, tiled)
            H, C = self.heads, self.out_ch
            out = out.reshape(B, n, H * C) if self.concat else out.mean(dim=2)
            return out + self.bias if self.bias is not None else out
        if edges is None:
            edges = edge_index(adj, 1 if tiled else B // Ba, self.heads)
        if edges.n != n or edges.H != self.heads or not edges.full or (B * n * self.heads) % edges.cols:
            raise ValueError(f'edges: a full index of {edges.graphs} graphs of {edges.n} nodes, {edges.H} heads; '
                             f'layer input has {B} graphs of {n} nodes, {self.heads} heads')
        return self.attend(x.reshape(-1, edges.cols // self.heads, x.shape[-1]), edges).view(B, n, -1)

    def attend(self, x: torch.Tensor, ei: EdgeIndex) -> torch.Tensor:
        """Edge-list path: ``x [G, N_in, F]`` (G copies of the index's input grid of N_in nodes; with
        ``ei.inputs`` only those rows are read) -> ``[G, N_out, out_dim]`` at the index's output
        nodes (bias included)."""
        if ei.inputs is not None:
            x = x.index_select(1, ei.inputs)
        G, N_in, _ = x.shape
        H, C = self.heads, self.out_ch
        z = F.linear(x, self.lin.weight)                            # [G, N_in, H C]
        a = F.linear(x, self.attention_weight())                    # [G, N_in, 2H]
        a_src = a[..., :H].reshape(G, -1)                           # [G, N_in H] node-head grid
        a_dst = a[..., H:].reshape(G, -1)
        out = _EdgeAttention.apply(a_src, a_dst, z.view(G, N_in * H, C), ei, self.negative_slope)
        out = out.view(G, -1, H * C) if self.concat else out.view(G, -1, H, C).mean(dim=2)
        return out + self.bias if self.bias is not None else out

    def _dense(self, x, adj, tiled: bool = False):
        B, n, _ = x.shape
        H, C = self.heads, self.out_ch
        z = self.lin(x).view(B, n, H, C)
        a_src = (z * self.att_src).sum(-1)          # [B, n, H]
        a_dst = (z * self.att_dst).sum(-1)          # [B, n, H]
        Ba = adj.shape[0]
        G = B // Ba
        # scores e[b, h, dst, src]
        e = a_dst.permute(0, 2, 1).unsqueeze(-1) + a_src.permute(0, 2, 1).unsqueeze(-2)
        if tiled:
            e = F.leaky_relu(e, self.negative_slope).view(G, Ba, H, n, n)
            m = adj.view(1, Ba, 1, n, n)
        else:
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


def path_graph_adj(n: int, batch: int = 1) -> torch.Tensor:
    """``[batch, n, n]`` bool adjacency of a path 0-1-...-(n-1) plus a chord every 7 nodes and
    self loops: a synthetic graph of degree ~3, like a building's topological map (tests, benchmarks)."""
    a = torch.eye(n, dtype=torch.bool)
    i = torch.arange(n - 1)
    a[i, i + 1] = True
    a[i + 1, i] = True
    j = torch.arange(0, max(n - 7, 0), 7)
    a[j, j + 7] = True
    a[j + 7, j] = True
    return a.unsqueeze(0).expand(batch, n, n).contiguous()
