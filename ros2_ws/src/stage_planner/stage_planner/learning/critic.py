"""Structure-aware centralised critic Q_tot (STAGE Eq. 8) and the counterfactual baseline (Eq. 10).

``Q_tot(s_t, a_t) = f_phi([h_t || h_{t+1} || psi(t)])`` where the critic's own bi-scale encoder
(separate weights from the actor's) embeds the nodes from the *team* features only (no self
features: the critic is centralised), ``h_t = ||_i h(p_t^i)`` and
``h_{t+1} = ||_i h(action_node(a^i))`` — both read from the current encoding (graph G_t), so the
joint action enters only through the transition h_t -> h_{t+1}.

:meth:`Critic.counterfactual_q` evaluates, for every robot i and every slot u, Q with robot i's
action replaced by u and teammates' actions fixed: ``[B, N, A]``; the chosen joint action's Q is
``q_cf[b, i, a_i]`` for any i. Eq. 10's baseline is then ``sum_u pi_i(u) q_cf[b, i, u]``
(:func:`counterfactual_baseline`).

Shapes: as in :mod:`stage_planner.learning.actor`; ``actions [B, N]`` long slot indices.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from stage_planner.learning import coordination
from stage_planner.learning.encoder import ELU, BiScaleEncoder, EncoderConfig, TimeEmbedding


@dataclass
class CriticConfig:
    """Everything needed to rebuild a :class:`Critic`."""

    f_team: int = 8
    num_robots: int = 2
    horizon: int = 30
    time_dim: int = 16
    head_hidden: int = 128
    f_joint: int = 0        # joint-action features fed to f_phi (coordination.F_ACT with team_distance; 0: none)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)   # in_dim is derived

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> 'CriticConfig':
        d = dict(d)
        d['encoder'] = EncoderConfig(**d['encoder'])
        return CriticConfig(**d)


class Critic(nn.Module):
    def __init__(self, cfg: CriticConfig):
        super().__init__()
        cfg.encoder.in_dim = cfg.f_team
        self.cfg = cfg
        H, N = cfg.encoder.hidden, cfg.num_robots
        self.encoder = BiScaleEncoder(cfg.encoder)
        self.time = TimeEmbedding(cfg.time_dim, cfg.horizon)
        self.f = nn.Sequential(nn.Linear(2 * N * H + cfg.time_dim + cfg.f_joint, cfg.head_hidden), ELU(),
                               nn.Linear(cfg.head_hidden, cfg.head_hidden), ELU(),
                               nn.Linear(cfg.head_hidden, 1))

    def embed(self, team_feat, adj, lr_adj, positions, action_nodes, t):
        """-> ``(h_t [B, N, H], h_act [B, N, A, H], psi [B, D])``."""
        B, N, A = action_nodes.shape
        # the encoder is read at the robots' nodes and their action nodes only
        h = self.encoder(team_feat, adj, lr_adj, query=torch.cat([positions, action_nodes.reshape(B, N * A)], 1))
        h_t = h[:, :N]                                                      # [B, N, H]
        h_act = h[:, N:].view(B, N, A, -1)
        return h_t, h_act, self.time(t)

    def _coord(self, coord, fn, *args):
        """Joint-action features (``coord = (act_dist, belief)``, :mod:`stage_planner.learning.coordination`)."""
        if not self.cfg.f_joint:
            return []
        if coord is None:
            raise ValueError(f'this critic needs coord=(act_dist, belief) ({self.cfg.f_joint} joint features)')
        return [fn(coord[0], coord[1], *args)]

    def q_value(self, team_feat, adj, lr_adj, positions, action_nodes, t, actions, coord=None):
        """Q_tot of the given joint action: ``[B]``."""
        h_t, h_act, psi = self.embed(team_feat, adj, lr_adj, positions, action_nodes, t)
        B, N, A, H = h_act.shape
        h_next = torch.gather(h_act, 2, actions.view(B, N, 1, 1).expand(B, N, 1, H)).squeeze(2)
        extra = self._coord(coord, coordination.joint_features, actions)
        return self.f(torch.cat([h_t.reshape(B, -1), h_next.reshape(B, -1), psi] + extra, -1)).squeeze(-1)

    def counterfactual_q(self, team_feat, adj, lr_adj, positions, action_nodes, t, actions, coord=None):
        """``[B, N, A]``: Q with robot i's slot replaced by u, teammates' slots fixed."""
        h_t, h_act, psi = self.embed(team_feat, adj, lr_adj, positions, action_nodes, t)
        B, N, A, H = h_act.shape
        h_next = torch.gather(h_act, 2, actions.view(B, N, 1, 1).expand(B, N, 1, H)).squeeze(2)
        # cf[b, i, u, j] = h_act[b, i, u] if j == i else h_next[b, j]
        eye = torch.eye(N, dtype=torch.bool, device=h_act.device).view(1, N, 1, N, 1)
        cf = torch.where(eye, h_act.unsqueeze(3), h_next.view(B, 1, 1, N, H))   # [B, N, A, N, H]
        z = torch.cat([h_t.reshape(B, 1, 1, N * H).expand(B, N, A, N * H),
                       cf.reshape(B, N, A, N * H),
                       psi.view(B, 1, 1, -1).expand(B, N, A, psi.shape[-1])]
                      + self._coord(coord, coordination.counterfactual_features, actions), dim=-1)
        return self.f(z).squeeze(-1)


def counterfactual_baseline(q_cf: torch.Tensor, log_probs: torch.Tensor) -> torch.Tensor:
    """Eq. 10: ``b[b, i] = sum_u pi_i(u) q_cf[b, i, u]``; invalid slots (log pi = -inf) add 0."""
    p = log_probs.exp()
    return (p * q_cf.masked_fill(p == 0, 0.0)).sum(-1)
