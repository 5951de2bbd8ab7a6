"""Decentralised STAGE actor (Section IV-B): one network shared by all robots.

Parameter sharing + agent id: every robot runs the *same* weights; robot i's node features are
``team_feat ⊕ self_feat[i] ⊕ onehot(i)`` (the one-hot lets shared weights still specialise per
robot, e.g. robot 1 probes while robot 2 commits). Per robot the bi-scale encoder gives
``h [n, H]``; the logit of action slot k is ``MLP(h[own node] ⊕ h[action_nodes[k]] ⊕ psi(t))``.
Invalid slots (``action_mask`` False) get logit ``-inf``; slot 0 (stay) is always valid, so
the distribution is never empty, and :func:`masked_log_probs` / :func:`masked_entropy` stay
finite when only one slot is valid.

Shapes (B episodes, N robots, n nodes, M mediators, A action slots):
    team_feat    ``[B, n, F_TEAM]``      self_feat  ``[B, N, n, F_SELF]``
    adj          ``[B, n, n]`` bool      lr_adj     ``[B, n+M, n+M]`` bool
    action_nodes ``[B, N, A]`` long      action_mask ``[B, N, A]`` bool
    positions    ``[B, N]`` long         t          ``[B]`` long
    logits (out) ``[B, N, A]`` (-inf at invalid slots)
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from stage_planner.learning.encoder import ELU, BiScaleEncoder, EncoderConfig, TimeEmbedding, gather_nodes


@dataclass
class ActorConfig:
    """Everything needed to rebuild an :class:`Actor`."""

    f_team: int = 8             # team feature width per node
    f_self: int = 4             # self feature width per node
    num_robots: int = 2         # N (width of the agent-id one-hot)
    horizon: int = 30           # T, scales psi(t)
    time_dim: int = 16          # psi(t) width
    head_hidden: int = 64       # hidden width of the logit MLP
    f_act: int = 0              # per-action features fed to the logit MLP (coordination.F_ACT with team_distance; 0: none)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)   # in_dim is derived

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> 'ActorConfig':
        d = dict(d)
        d['encoder'] = EncoderConfig(**d['encoder'])
        return ActorConfig(**d)


def masked_log_probs(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """log pi over slots; ``-inf`` at invalid slots, finite elsewhere (mask must have a True)."""
    return torch.log_softmax(logits.masked_fill(~mask, float('-inf')), dim=-1)


def masked_entropy(logp: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``[..., A]`` log-probs -> ``[...]`` entropy, treating 0 * log 0 as 0 (no NaN)."""
    lp = logp.masked_fill(~mask, 0.0)
    return -(lp.exp() * lp).sum(-1)


class Actor(nn.Module):
    """Shared decentralised actor; ``forward`` returns masked logits ``[B, N, A]``."""

    def __init__(self, cfg: ActorConfig):
        super().__init__()
        cfg.encoder.in_dim = cfg.f_team + cfg.f_self + cfg.num_robots
        self.cfg = cfg
        H = cfg.encoder.hidden
        self.encoder = BiScaleEncoder(cfg.encoder)
        self.time = TimeEmbedding(cfg.time_dim, cfg.horizon)
        self.head = nn.Sequential(nn.Linear(2 * H + cfg.time_dim + cfg.f_act, cfg.head_hidden), ELU(),
                                  nn.Linear(cfg.head_hidden, cfg.head_hidden), ELU(),
                                  nn.Linear(cfg.head_hidden, 1))

    def node_inputs(self, team_feat: torch.Tensor, self_feat: torch.Tensor) -> torch.Tensor:
        """``[N*B, n, F_TEAM + F_SELF + N]`` per-robot node features, robot-major: row ``i * B + b`` is
        robot i of episode b (so the robots' graphs are N tiled copies of the episode batch)."""
        B, N, n, _ = self_feat.shape
        ids = torch.eye(N, dtype=team_feat.dtype, device=team_feat.device)   # [N, N]
        x = torch.cat([team_feat.unsqueeze(0).expand(N, B, n, team_feat.shape[-1]),
                       self_feat.transpose(0, 1),
                       ids.view(N, 1, 1, N).expand(N, B, n, N)], dim=-1)
        return x.reshape(N * B, n, -1)

    def forward(self, team_feat, self_feat, adj, lr_adj, action_nodes, action_mask, positions, t, act_feat=None):
        """``act_feat [B, N, A, f_act]`` (only when ``cfg.f_act > 0``): per-action inputs of the head,
        :func:`stage_planner.learning.coordination.actor_features`."""
        B, N, n, _ = self_feat.shape
        A = action_nodes.shape[-1]
        # the encoder is read at each robot's own node and its action nodes only
        query = torch.cat([positions.t().reshape(N * B, 1), action_nodes.transpose(0, 1).reshape(N * B, A)], 1)
        h = self.encoder(self.node_inputs(team_feat, self_feat), adj, lr_adj, query=query, tiled=True)
        own, act = h[:, :1], h[:, 1:]                                           # [N*B, 1, H], [N*B, A, H]
        tau = self.time(t).repeat(N, 1).unsqueeze(1)                            # [N*B, 1, D]
        parts = [own.expand(-1, A, -1), act, tau.expand(-1, A, -1)]
        if self.cfg.f_act:
            if act_feat is None:
                raise ValueError(f'this actor needs act_feat [B, N, A, {self.cfg.f_act}]')
            parts.append(act_feat.transpose(0, 1).reshape(N * B, A, self.cfg.f_act).to(h.dtype))
        z = torch.cat(parts, dim=-1)
        logits = self.head(z).squeeze(-1).view(N, B, A).transpose(0, 1)
        return logits.masked_fill(~action_mask, float('-inf'))

    def distribution(self, *args):
        """``(log_probs [B, N, A], logits)`` for the same arguments as :meth:`forward`."""
        logits = self.forward(*args)
        mask = args[5]
        return masked_log_probs(logits, mask), logits
