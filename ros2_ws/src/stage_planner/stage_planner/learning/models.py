"""Model factory: the actor and critic a :class:`TrainConfig` describes for a map."""
from __future__ import annotations

from stage_planner.core.observation import F_SELF, F_TEAM, MapStatic
from stage_planner.learning.actor import Actor, ActorConfig
from stage_planner.learning.coordination import F_ACT
from stage_planner.learning.critic import Critic, CriticConfig
from stage_planner.learning.encoder import EncoderConfig
from stage_planner.learning.learned_policy import EXTRA_TEAM
from stage_planner.learning.train_config import TrainConfig


def build_models(cfg: TrainConfig, static: MapStatic):
    """``(actor, critic)`` with separate encoders of the same hyperparameters, sized for ``static``
    (``N`` robots, horizon ``T``)."""
    def enc():
        return EncoderConfig(hidden=cfg.hidden, heads=cfg.heads, k_hops=cfg.k_hops,
                             bi_scale=cfg.bi_scale, long_range=cfg.long_range)
    fc = F_ACT if cfg.team_distance else 0
    actor = Actor(ActorConfig(f_team=F_TEAM + EXTRA_TEAM, f_self=F_SELF, num_robots=static.N, horizon=static.T,
                              time_dim=cfg.time_dim, head_hidden=cfg.head_hidden, f_act=fc, encoder=enc()))
    critic = Critic(CriticConfig(f_team=F_TEAM + EXTRA_TEAM, num_robots=static.N, horizon=static.T,
                                 time_dim=cfg.time_dim, head_hidden=2 * cfg.head_hidden, f_joint=fc, encoder=enc()))
    return actor, critic
