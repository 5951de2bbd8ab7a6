"""Bi-scale GAT node encoder (STAGE Section IV-A, Eqs. 5-7).

* k-hop local GAT: ``k`` GAT layers over ``adj`` (G_t + self loops), so a node sees its k-hop
  neighbourhood on the *revealed* graph.
* Distance-augmented long-range GAT: 2 GAT layers over ``lr_adj``, the graph of the n real nodes
  followed by M mediator slots (for each confirmed vulnerable-edge endpoint v_p: edges
  v_p -> d and d -> v for every v in its Eq. 5 distance-drop set). Two layers carry v_p's message
  to every v of its drop set in one forward pass. Mediator input features are one learned
  embedding vector. Self loops are added here (every node keeps its own state; a node outside
  every drop set gets h_lr from itself only), so the observation need not contain them.
* Gated fusion (Eqs. 6-7): ``kappa_v = sigmoid(w_g^T [h_loc; h_lr] + b_g)`` (one scalar per
  node), ``h = LayerNorm((1 - kappa) h_loc + kappa h_lr)``.

Flags (ablations of Table I):
* ``bi_scale=False``: no GAT at all. Each node is embedded independently by a 2-layer MLP of
  the same width (Linear-ELU-Linear-ELU) followed by LayerNorm; the graph enters only through
  the node features (e.g. distances/neighbour statuses the observation already carries).
* ``long_range=False``: local GAT only, ``h = LayerNorm(h_loc)`` (no mediator graph, no gate).

Shapes:
    x:      ``[B, n, F]`` node input features.
    adj:    ``[B_a, n, n]`` bool, ``adj[b, dst, src]``; ``B`` a multiple of ``B_a`` (graph b uses
            adjacency ``b // (B // B_a)``, or ``b % B_a`` with ``tiled``, see
            :class:`stage_planner.learning.gat.GATLayer`).
    lr_adj: ``[B_a, n + M, n + M]`` bool (ignored unless ``bi_scale and long_range``).
    query:  optional ``[B, K]`` long node indices (< n) per graph.
    out:    ``[B, n, hidden]``, or ``[B, K, hidden]`` at the query nodes.
"""
from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass

import torch
from torch import nn
import torch.nn.functional as F

from stage_planner.learning.gat import GATLayer, cached_edge_index, cached_rows, row_index, tree_index


class _ELU(torch.autograd.Function):
    """ELU (alpha 1) as ``max(x, exp(min(x, 0)) - 1)``: ``e^x >= 1 + x``, so the max is x for x > 0 and
    ``e^x - 1`` otherwise. torch's ELU evaluates expm1, which is not vectorised on CPU, exp is;
    ``exp - 1`` differs from it by < 1e-7 (absolute) near 0."""

    @staticmethod
    def forward(ctx, x):
        m = x.clamp(max=0.0)
        y = torch.maximum(x, m.exp_().sub_(1.0), out=m)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, g):
        y, = ctx.saved_tensors
        return torch.ops.aten.elu_backward(g, 1.0, 1.0, 1.0, True, y)


def elu(x: torch.Tensor) -> torch.Tensor:
    """ELU with alpha 1 (same values as ``F.elu`` up to float rounding), see :class:`_ELU`."""
    return _ELU.apply(x)


class ELU(nn.Module):
    """``nn.ELU()`` computed by :func:`elu`."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return elu(x)


def gather_nodes(h: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``h [G, n, H]``, ``idx [G, K]`` long -> ``[G, K, H]`` (h[g, idx[g, k]])."""
    return torch.gather(h, 1, idx.unsqueeze(-1).expand(*idx.shape, h.shape[-1]))


@dataclass
class EncoderConfig:
    """Hyperparameters needed to rebuild an encoder (stored in model cards)."""

    in_dim: int = 8            # node input feature width
    hidden: int = 32           # embedding width (heads * per-head width)
    heads: int = 4             # attention heads per GAT layer
    k_hops: int = 2            # local GAT layers (k-hop receptive field on G_t)
    lr_layers: int = 2         # long-range GAT layers (2: v_p -> mediator -> v)
    bi_scale: bool = True      # False: per-node MLP instead of any GAT (ablation)
    long_range: bool = True    # False: local GAT only (ablation)

    def to_dict(self) -> dict:
        return asdict(self)


class _GATStack(nn.Module):
    """``layers`` GAT layers with ELU and residual connections, width ``hidden``."""

    def __init__(self, hidden: int, heads: int, layers: int):
        super().__init__()
        if hidden % heads:
            raise ValueError(f'hidden {hidden} not divisible by heads {heads}')
        self.heads = heads
        self.layers = nn.ModuleList(GATLayer(hidden, hidden // heads, heads) for _ in range(layers))

    def forward(self, h: torch.Tensor, adj: torch.Tensor, self_loops: bool = True, tiled: bool = False,
                nodes: torch.Tensor | None = None) -> torch.Tensor:
        """``h [B, n, hidden]`` -> ``[B, n, hidden]``, or ``[U, hidden]`` at ``nodes [U]`` (flat ids
        ``b * n + v``). ``self_loops``: every node also attends to itself (added here, ``adj`` is not
        copied). ``tiled``: graph b uses adjacency ``b % B_a``. See :meth:`plan` for how the output
        at ``nodes`` is computed on the edge-list path."""
        B, n = h.shape[0], adj.shape[-1]
        plan = self.plan(B, adj, self_loops, tiled, nodes) if nodes is not None else None
        if plan is not None:
            return self.run(h.reshape(B * n, -1), plan)
        return self.whole(h, adj, self_loops, tiled, nodes)

    def whole(self, h: torch.Tensor, adj: torch.Tensor, self_loops: bool = True, tiled: bool = False,
              nodes: torch.Tensor | None = None) -> torch.Tensor:
        """:meth:`forward` on the whole input (all layers at all nodes, but the last at ``nodes``)."""
        L = len(self.layers)
        B, n = h.shape[0], adj.shape[-1]
        if not L or not self.layers[0].auto_sparse(B, n):
            a = _with_self_loops(adj) if self_loops and L else adj
            for layer in self.layers:
                h = h + elu(layer(h, a, sparse=False, tiled=tiled))
            return h if nodes is None else h.reshape(B * n, -1).index_select(0, nodes)
        edges = self._edges(B, adj, self_loops, tiled)
        for layer in (self.layers if nodes is None else self.layers[:-1]):
            h = h + elu(layer(h, adj, edges=edges))
        if nodes is None:
            return h
        flat = h.reshape(B * n, -1)
        out = self.layers[-1].attend(flat.unsqueeze(0), cached_rows(row_index, edges, nodes, B // edges.graphs))[0]
        return flat.index_select(0, nodes) + elu(out)

    def _edges(self, B: int, adj: torch.Tensor, self_loops: bool, tiled: bool):
        # one edge list for all layers, shared by every model that reads this adjacency tensor
        # (cached_edge_index); with tiled copies it covers one copy only
        return cached_edge_index(adj, 1 if tiled else B // adj.shape[0], self.heads, self_loops)

    def plan(self, B: int, adj: torch.Tensor, self_loops: bool, tiled: bool, nodes: torch.Tensor):
        """How the output at ``nodes`` is computed from the input nodes it depends on only (edge-list
        path, at most two layers): the last layer at ``nodes``, the one before (if any) at their
        in-neighbours (:func:`tree_index`) when those are fewer than the batch's nodes. ``reads`` =
        the input nodes needed. None: the stack needs its whole input."""
        L, n = len(self.layers), adj.shape[-1]
        if not L or L > 2 or not self.layers[0].auto_sparse(B, n):
            return None
        edges = self._edges(B, adj, self_loops, tiled)
        copies = B // edges.graphs
        if L == 1:
            ri = cached_rows(row_index, edges, nodes, copies)
            return {'nodes': nodes, 'row': ri, 'reads': ri.inputs}
        tree = cached_rows(tree_index, edges, nodes, copies) if self_loops else None
        if tree is None or tree[0].numel() >= 0.75 * B * n:
            return None
        sources, first, second, own = tree
        return {'sources': sources, 'first': first, 'second': second, 'own': own, 'reads': first.inputs}

    def run(self, table: torch.Tensor, plan: dict, lookup=None) -> torch.Tensor:
        """The stack's output ``[U, hidden]`` by ``plan``; ``table [R, hidden]`` holds the input nodes,
        ``lookup(ids)`` gives the table rows of input node ids (default: the ids themselves)."""
        look = (lambda ids: ids) if lookup is None else lookup
        if 'row' in plan:
            ri = plan['row']
            out = self.layers[0].attend(table.unsqueeze(0), dataclasses.replace(ri, inputs=look(ri.inputs)))[0]
            return table.index_select(0, look(plan['nodes'])) + elu(out)
        first = dataclasses.replace(plan['first'], inputs=look(plan['first'].inputs))
        h1 = table.index_select(0, look(plan['sources'])) + elu(self.layers[0].attend(table.unsqueeze(0), first)[0])
        out = self.layers[1].attend(h1.unsqueeze(0), plan['second'])[0]
        return h1.index_select(0, plan['own']) + elu(out)


def _with_self_loops(adj: torch.Tensor) -> torch.Tensor:
    if adj.diagonal(dim1=-2, dim2=-1).all():      # O(n) check: the observation already has them
        return adj
    n = adj.shape[-1]
    return adj | torch.eye(n, dtype=torch.bool, device=adj.device)


class BiScaleEncoder(nn.Module):
    """Bi-scale GAT encoder; see the module docstring for the maths and shapes."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.cfg = cfg
        H = cfg.hidden
        self.inp = nn.Linear(cfg.in_dim, H)
        if cfg.bi_scale:
            self.local = _GATStack(H, cfg.heads, cfg.k_hops)
            if cfg.long_range:
                self.mediator = nn.Parameter(torch.zeros(H))   # learned mediator input embedding
                nn.init.normal_(self.mediator, std=0.1)
                self.lr = _GATStack(H, cfg.heads, cfg.lr_layers)
                self.gate = nn.Linear(2 * H, 1)                # w_g, b_g of Eq. 6
        else:
            self.mlp = nn.Sequential(ELU(), nn.Linear(H, H), ELU())
        self.norm = nn.LayerNorm(H)

    def forward(self, x: torch.Tensor, adj: torch.Tensor, lr_adj: torch.Tensor | None = None,
                return_parts: bool = False, query: torch.Tensor | None = None, tiled: bool = False):
        """``query [B, K]`` node indices: the embeddings of those nodes only, ``[B, K, hidden]`` (= the
        full output gathered there, computed where it is read: each distinct query node once, the
        last GAT layers at the query nodes and their in-neighbours). ``tiled``: graph b uses
        adjacency ``b % B_a``, see :class:`GATLayer`."""
        cfg = self.cfg
        B, n, _ = x.shape
        H = cfg.hidden
        # h0 = inp(x) [B, n, H]; with a query, where it is read only
        h0 = self.inp(x) if query is None else None
        if query is None:
            nodes = None
        else:                                                  # distinct (graph, node) pairs
            flat = (torch.arange(B).unsqueeze(1) * n + query).reshape(-1)
            mark = torch.zeros(B * n, dtype=torch.bool)
            mark[flat] = True
            nodes = mark.nonzero().squeeze(1)                  # [U] sorted flat ids b * n + v
            slot = torch.empty(B * n, dtype=torch.long)
            slot[nodes] = torch.arange(nodes.numel())
            back = slot[flat].view(B, -1)                      # [B, K] row of each query

        def finish(out, parts):
            if nodes is not None:   # [U, ...] rows -> [B, K, ...] (the parts only when asked for)
                rows = back.reshape(-1)
                out = out.index_select(0, rows).view(*back.shape, *out.shape[1:])
                parts = {k: v.index_select(0, rows).view(*back.shape, *v.shape[1:])
                         for k, v in parts.items()} if return_parts else parts
            return (out, parts) if return_parts else out

        if not cfg.bi_scale:
            return finish(self.norm(self.mlp(h0 if nodes is None else self.inp(x.reshape(B * n, -1)[nodes]))), {})
        if lr_adj is None and cfg.long_range:
            raise ValueError('long_range encoder needs lr_adj')
        M = lr_adj.shape[-1] - n if cfg.long_range else 0
        lr_nodes = None if nodes is None else nodes + torch.div(nodes, n, rounding_mode='floor') * M
        plan_l = plan_r = None
        if nodes is not None:
            plan_l = self.local.plan(B, adj, True, tiled, nodes)
            plan_r = self.lr.plan(B, lr_adj, True, tiled, lr_nodes) if cfg.long_range else {'reads': nodes[:0]}
        if plan_l is not None and plan_r is not None:
            # every stack reads a few nodes only: embed just those (h0 of the others is never used)
            h_loc, h_lr = self._sparse_stacks(x, (plan_l, plan_r), n, M)
        else:
            h0 = self.inp(x) if h0 is None else h0
            h_loc = self.local.run(h0.reshape(B * n, H), plan_l) if plan_l is not None else \
                self.local.whole(h0, adj, tiled=tiled, nodes=nodes)
            if cfg.long_range:
                lr_in = torch.cat([h0, self.mediator.expand(B, M, H)], dim=1)
                h_lr = self.lr.run(lr_in.reshape(B * (n + M), H), plan_r) if plan_r is not None else \
                    self.lr.whole(lr_in, lr_adj, tiled=tiled, nodes=lr_nodes)
                if nodes is None:
                    h_lr = h_lr[:, :n]
        if not cfg.long_range:
            return finish(self.norm(h_loc), {'h_loc': h_loc})
        kappa = torch.sigmoid(self.gate(torch.cat([h_loc, h_lr], dim=-1)))   # [B, n, 1] or [U, 1]
        out = self.norm((1 - kappa) * h_loc + kappa * h_lr)
        return finish(out, {'h_loc': h_loc, 'h_lr': h_lr, 'kappa': kappa})

    def _sparse_stacks(self, x: torch.Tensor, plans, n: int, M: int):
        """``(h_loc, h_lr)`` at the query nodes from the plans of both stacks (:meth:`_GATStack.plan`):
        the input embedding is computed at the nodes they read only; the long-range graph's
        mediators (node ids ``>= n`` of each graph) all read the one mediator embedding."""
        B = x.shape[0]
        plan_l, plan_r = plans
        lr_reads = plan_r['reads'].long()
        g, v = torch.div(lr_reads, n + M, rounding_mode='floor'), lr_reads % (n + M)
        used = torch.zeros(B * n, dtype=torch.bool)
        used[plan_l['reads'].long()] = True
        used[(g * n + v)[v < n]] = True
        rows = used.nonzero().squeeze(1)
        slot = torch.empty(B * n, dtype=torch.long)
        slot[rows] = torch.arange(rows.numel())
        h0 = self.inp(x.reshape(B * n, -1).index_select(0, rows))          # [R, H] the nodes read
        h_loc = self.local.run(h0, plan_l, lambda ids: slot.index_select(0, ids.long()))
        if not self.cfg.long_range:
            return h_loc, None
        table = torch.cat([h0, self.mediator.unsqueeze(0)])               # row R: every mediator

        def lookup(ids):
            ids = ids.long()
            gi, vi = torch.div(ids, n + M, rounding_mode='floor'), ids % (n + M)
            return torch.where(vi < n, slot.index_select(0, gi * n + vi.clamp(max=n - 1)), rows.numel())
        return h_loc, self.lr.run(table, plan_r, lookup)


class TimeEmbedding(nn.Module):
    """psi(t): ``[B]`` integer step -> ``[B, dim]``.

    Fixed features ``[t/T, sin(2 pi k t / 2T), cos(2 pi k t / 2T)]`` for k = 1..4 (T = horizon),
    then a learned Linear + ELU. Works for any t (no table lookup)."""

    def __init__(self, dim: int = 16, horizon: int = 30, freqs: int = 4):
        super().__init__()
        self.horizon = max(int(horizon), 1)
        self.register_buffer('k', torch.arange(1, freqs + 1, dtype=torch.float32), persistent=False)
        self.lin = nn.Linear(1 + 2 * freqs, dim)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        tt = t.float().unsqueeze(-1) / self.horizon                 # [B, 1]
        ang = torch.pi * tt * self.k                                # [B, freqs]
        return elu(self.lin(torch.cat([tt, torch.sin(ang), torch.cos(ang)], dim=-1)))
