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
            adjacency ``b // (B // B_a)``, see :class:`stage_planner.learning.gat.GATLayer`).
    lr_adj: ``[B_a, n + M, n + M]`` bool (ignored unless ``bi_scale and long_range``).
    out:    ``[B, n, hidden]``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
import torch.nn.functional as F

from stage_planner.learning.gat import GATLayer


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
        self.layers = nn.ModuleList(GATLayer(hidden, hidden // heads, heads) for _ in range(layers))

    def forward(self, h: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        n = adj.shape[-1]
        # one edge-list extraction shared by all layers when they take the sparse path
        edges = adj.nonzero(as_tuple=True) if self.layers and self.layers[0].auto_sparse(h.shape[0], n) else None
        for layer in self.layers:
            h = h + F.elu(layer(h, adj, edges=edges))
        return h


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
            self.mlp = nn.Sequential(nn.ELU(), nn.Linear(H, H), nn.ELU())
        self.norm = nn.LayerNorm(H)

    def forward(self, x: torch.Tensor, adj: torch.Tensor, lr_adj: torch.Tensor | None = None,
                return_parts: bool = False):
        h0 = self.inp(x)                                       # [B, n, H]
        cfg = self.cfg
        if not cfg.bi_scale:
            out = self.norm(self.mlp(h0))
            return (out, {}) if return_parts else out
        h_loc = self.local(h0, _with_self_loops(adj))
        if not cfg.long_range:
            out = self.norm(h_loc)
            return (out, {'h_loc': h_loc}) if return_parts else out
        if lr_adj is None:
            raise ValueError('long_range encoder needs lr_adj')
        B, n, H = h0.shape
        M = lr_adj.shape[-1] - n
        med = self.mediator.expand(B, M, H)
        h_lr = self.lr(torch.cat([h0, med], dim=1), _with_self_loops(lr_adj))[:, :n]
        kappa = torch.sigmoid(self.gate(torch.cat([h_loc, h_lr], dim=-1)))   # [B, n, 1]
        out = self.norm((1 - kappa) * h_loc + kappa * h_lr)
        if return_parts:
            return out, {'h_loc': h_loc, 'h_lr': h_lr, 'kappa': kappa}
        return out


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
        return F.elu(self.lin(torch.cat([tt, torch.sin(ang), torch.cos(ang)], dim=-1)))
