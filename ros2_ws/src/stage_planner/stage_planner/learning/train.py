"""``stage-train``: STAGE's entropy-regularised counterfactual policy gradient (Algorithm 1, Eqs. 8-13).

One *update* = roll out ``B`` episodes synchronously with the current stochastic actors
(:class:`stage_planner.core.env.SearchEnv`), then

* critic (Eq. 9): ``critic_steps`` full-batch steps on ``(Q_tot(s_t, a_t) - y_t)^2`` with the
  one-step TD target ``y_t = r~_t + gamma * Q_tgt(s_{t+1}, a_{t+1})`` (SARSA: the next joint action
  actually taken, an unbiased sample of Eq. 9's sum over a_{t+1}; 0 after the episode ends; the
  horizon is part of the state through psi(t), so time-outs are true terminals).
  ``td_lambda > 0`` replaces it by the TD(lambda) return over the same target critic.
  ``Q_tgt`` is a Polyak-averaged copy of the critic (rate ``target_tau``).
* reward ``r~_t = reward_scale * (r_t + lambda_info * r_info_t)`` with ``r_t = -1`` per move and
  ``r_info_t`` = sum over the vulnerable edges revealed by that step of the binary entropy (bits)
  of their prior passability: the information the team gained about the topology (1 bit for a
  p = 0.5 edge, 0 for an edge whose status was certain).
* actor (Eqs. 10-13): per robot i, ``A_i = Q(s, a) - sum_u pi_i(u) Q(s, (u, a^-i))`` from
  :meth:`stage_planner.learning.critic.Critic.counterfactual_q`; advantages standardised over the batch;
  loss ``-mean[(A_i - beta log pi_i(a_i)).detach() * log pi_i(a_i)]`` (Eq. 13, sampled form).
  ``counterfactual=False`` (ablation): ``A_i = Q_tot(s, a)`` — no baseline, only divided by its
  batch std (no centring, which would be a baseline again). ``entropy_reg=False``: beta = 0.
* every ``eval_every`` updates the greedy policy is evaluated on a fixed set of episodes (same seed
  each time, so evaluations are comparable) and the best actor is kept; the output is the best.

Output: FILE.pt (actor state_dict + metadata, :mod:`stage_planner.learning.checkpoint`), FILE.json (model
card), FILE.curve.csv and FILE.curve.png (greedy mean capture time vs updates/episodes).
"""
from __future__ import annotations

import copy
import sys
import time
from typing import Dict, List, Optional

import numpy as np
import torch
from torch import nn

from stage_planner.core.env import EnvConfig, SearchEnv
from stage_planner.core.evaluate import evaluate
from stage_planner.core.machine import git_commit, limit_threads
from stage_planner.core.policy import act_live
from stage_planner.learning.actor import masked_entropy
from stage_planner.learning.critic import counterfactual_baseline
from stage_planner.learning.learned_policy import (LearnedPolicy, actor_args, blind_observation, distinct_states,
                                                    obs_tensors, take_episodes)
from stage_planner.learning.models import build_models
from stage_planner.learning.parallel import Group, Processes, seed_offset, share
from stage_planner.learning.train_config import TrainConfig
from stage_planner.planners.baselines import BASELINES
from stage_planner.planners.milp_planner import MilpConfig, MilpPlanner


def _param_groups(module: nn.Module, lr_head: float, lr_enc: float):
    enc = [p for n, p in module.named_parameters() if n.startswith('encoder.')]
    rest = [p for n, p in module.named_parameters() if not n.startswith('encoder.')]
    return [{'params': rest, 'lr': lr_head}, {'params': enc, 'lr': lr_enc}]


def binary_entropy_bits(p: np.ndarray) -> np.ndarray:
    """``[E]`` entropy in bits of each edge's passability prior ``p [E]`` (the info reward per reveal)."""
    p = np.clip(np.asarray(p, dtype=np.float64), 1e-12, 1 - 1e-12)
    return -(p * np.log2(p) + (1 - p) * np.log2(1 - p))


# --------------------------------------------------------------------------- actor loss
def actor_loss(logp: torch.Tensor, actions: torch.Tensor, adv: torch.Tensor, beta: float,
               weight: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Negative entropy-regularised policy-gradient surrogate (minimise it).

    ``logp [S, N, A]`` masked log-probs, ``actions [S, N]``, ``adv [S, N]`` (no grad), optional
    ``weight [S, 1]`` or ``[S, N]`` per-row (per-robot) weight (the probability the row is reached,
    ``expected_capture``; 0 for an explorer's own prefix action).
    ``-mean[(A - beta log pi(a)).detach() * log pi(a)]``: Eq. 13 with the sampled action, whose
    expected gradient is that of ``-mean[A log pi(a) + beta H(pi)]``.
    """
    logp_a = logp.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    per = (adv - beta * logp_a).detach() * logp_a
    return -(per if weight is None else per * weight).mean()


def anchor_kl(anchor_logits: torch.Tensor, logp: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean ``KL(pi_anchor || pi)`` per (row, robot): ``anchor_logits [S, N, A]`` of the frozen
    cloned actor, ``logp [S, N, A]`` the actor's masked log-probs, ``mask [S, N, A]`` valid slots
    (invalid ones count 0, so no ``-inf - -inf``)."""
    lq = torch.log_softmax(anchor_logits.detach(), -1)
    per = torch.where(mask, lq.exp() * (lq - logp), torch.zeros_like(logp))
    return per.sum(-1).mean()


# --------------------------------------------------------------------------- trainer
# the MILP demonstrations may use this share of max_minutes (their cost grows with the map and the
# team, and they run before the first update); the policy gradient keeps the rest
DEMO_BUDGET_SHARE = 0.5
# a clone that takes its teacher's action in fewer of the demonstrated decisions than this is told
# to be underfit in the log (errors compound over a team's steps: a few % of wrong moves cost moves)
CLONE_FIT = 0.95


class Trainer:
    """Holds models, optimisers and the env; :meth:`update` runs one rollout + learning step.
    ``group``: this process's place in a data-parallel run (:mod:`stage_planner.learning.parallel`);
    it rolls out its share of the ``batch_episodes`` with its own seeds."""

    def __init__(self, cfg: TrainConfig, topo, group: Optional[Group] = None):
        self.cfg, self.topo = cfg, topo
        self.group = group or Group()
        self.seed = cfg.seed + seed_offset(self.group.rank)       # this process's episodes
        torch.manual_seed(cfg.seed)
        self.env = SearchEnv(topo, EnvConfig(batch_size=self._share(cfg.batch_episodes), seed=self.seed,
                                             expected_capture=cfg.expected_capture))
        self.static = self.env.static
        self.actor, self.critic = build_models(cfg, self.static)
        self.group.same_start(self.actor, self.critic)
        self.target = copy.deepcopy(self.critic).requires_grad_(False)
        self.opt_a = torch.optim.Adam(_param_groups(self.actor, cfg.lr_actor, cfg.lr_encoder))
        for g in self.opt_a.param_groups:          # actor_lr_after_imitation scales these
            g['initial_lr'] = g['lr']
        self.opt_c = torch.optim.Adam(_param_groups(self.critic, cfg.lr_critic, cfg.lr_encoder))
        self.gen = torch.Generator().manual_seed(self.seed + 1)
        self.np_rng = np.random.default_rng(self.seed + 2)
        self.info_bits = binary_entropy_bits(self.static.prior)          # [E]
        self.episodes_done = 0
        # imitation: a rule-based teacher labels every state the actor's rollouts visit (DAgger);
        # the MILP is too slow for that, so it labels the states of its own greedy rollouts instead
        self.teacher, self.demo, self.milp = None, None, None
        self.anchor = None           # the frozen cloned actor (anchor_kl), set by pretrain()
        self.demo_deadline = time.monotonic() + 60.0 * cfg.max_minutes * DEMO_BUDGET_SHARE
        self.demo_steps_cut = []     # per demonstrations() call: the team step it stopped at, None if complete
        self.clone_accuracy = None   # demo_accuracy() after the behaviour cloning (train() sets it)
        if cfg.imitation == 'milp':
            self.milp = MilpPlanner(topo, MilpConfig(horizon=cfg.milp_horizon, time_limit=cfg.milp_time_limit))
            self.demo = self.demonstrations(self.milp)
        elif cfg.imitation is not None:
            self.teacher = BASELINES[cfg.imitation]()

    def _share(self, total: int) -> int:
        return share(total, self.group.world, self.group.rank)

    # ---- rollout --------------------------------------------------------
    @torch.no_grad()
    def demonstrations(self, teacher, driver=None, round_: int = 0) -> Dict[str, torch.Tensor]:
        """Rows ``[R, ...]`` of the states of ``imitation_demo_episodes`` greedy episodes (real
        captures) driven by ``driver`` (default: the teacher itself; DAgger round ``round_``: the
        actor), each labelled by the teacher: the actor's input tensors plus ``teacher [R, N]``, the
        teacher's action slots. Past ``demo_deadline`` (a share of ``max_minutes`` from the
        trainer's start, :data:`DEMO_BUDGET_SHARE`) the episodes stop at the current team step,
        after at least one; ``demo_steps_cut`` records where."""
        cfg = self.cfg
        env = SearchEnv(self.topo, EnvConfig(batch_size=self._share(cfg.imitation_demo_episodes),
                                             seed=self.seed + 3 + 1000 * round_))
        obs, rows = env.reset(), []
        cut = None
        while not env.done.all():
            if rows and time.monotonic() > self.demo_deadline:
                cut = len(rows)          # the rows so far are valid demonstrations of the early steps
                break
            live = torch.from_numpy(np.flatnonzero(~env.done))
            a = act_live(teacher, obs, None, True, ~env.done)
            ot = obs_tensors(self._view(obs), cfg.team_distance)
            ot['teacher'] = torch.from_numpy(a)
            rows.append({k: v[live] for k, v in ot.items()})
            obs, _, _, _ = env.step(a if driver is None else driver.act(obs, self.np_rng, greedy=True))
        self.demo_steps_cut.append(cut)
        return {k: torch.cat([r[k] for r in rows]) for k in rows[0]}

    def _view(self, obs):
        return blind_observation(self.static, obs) if self.cfg.structure_blind else obs

    def exploring_prefix(self, B: int) -> np.ndarray:
        """``[B]`` int: length of each episode's exploring prefix (exploring starts).

        A fraction ``explore_frac`` of the episodes first take ``1..explore_max_steps`` (uniform)
        exploring actions (:meth:`_explore_probs`); their learning starts from the state reached (the
        belief and knowledge stay exact, so it is a true state of the problem). Why: the
        on-policy gradient only improves states the policy visits; a detour it has stopped taking
        (robot 2's long route on simple_case) is never re-evaluated once entropy has annealed.
        A broad restart distribution is the classical remedy (Monte Carlo exploring starts;
        Kakade & Langford's restart distribution for conservative policy iteration).
        """
        cfg = self.cfg
        k = self.np_rng.integers(1, cfg.explore_max_steps + 1, size=B)
        return np.where(self.np_rng.random(B) < cfg.explore_frac, k, 0)

    def _explore_probs(self, obs, goals: np.ndarray, actor_probs: torch.Tensor) -> torch.Tensor:
        """``[B, N, A]`` action distribution of the exploring prefix.

        'uniform': uniform over the valid actions. 'goal': a robot with a goal (``goals >= 0``) takes
        a next hop on a shortest path of G_t towards it (uniform among ties; stays once there;
        uniform if unreachable), the others keep the actor's distribution -- so one robot makes a
        consistent multi-step detour while its teammates act as usual."""
        mask = torch.from_numpy(obs.action_mask).float()
        uni = mask / mask.sum(-1, keepdim=True)
        if self.cfg.explore_mode == 'uniform':
            return uni
        B, N, A = mask.shape
        g = np.maximum(goals, 0)
        d = obs.dist[np.arange(B)[:, None, None], obs.action_nodes, g[:, :, None]]   # [B, N, A] hops to goal
        d = np.where(obs.action_mask, d, np.inf)
        best = d.min(-1, keepdims=True)
        near = torch.from_numpy((d == best) & np.isfinite(best)).float()
        to_goal = torch.where(near.sum(-1, keepdim=True) > 0, near / near.sum(-1, keepdim=True).clamp_min(1), uni)
        return torch.where(torch.from_numpy(goals >= 0)[..., None], to_goal, actor_probs)

    @torch.inference_mode()
    def rollout(self) -> Dict[str, torch.Tensor]:
        """Returns a dict of ``[S, B, ...]`` tensors (S = steps until all B episodes ended);
        ``learn [S, B]`` marks the live steps taken by the actor (not by an exploring prefix),
        ``learn_robot [S, B, N]`` the robots whose actions there are learned from;
        ``critic_row [S, B]`` adds each prefix's last step (critic-only data)."""
        env = self.env
        obs = env.reset()
        prefix = self.exploring_prefix(env.B)
        s = self.static
        # 'goal' exploration: each robot heads for its own random node, or (-1) follows the actor
        goals = np.where(self.np_rng.random((env.B, s.N)) < 0.5, self.np_rng.integers(0, s.n, (env.B, s.N)), -1)
        follower = torch.from_numpy(goals < 0) if self.cfg.explore_mode == 'goal' \
            else torch.zeros(env.B, s.N, dtype=torch.bool)          # [B, N] acts from the actor in a prefix
        steps: List[Dict[str, torch.Tensor]] = []
        while not env.done.all():
            live = torch.from_numpy(~env.done)
            ot = obs_tensors(self._view(obs), self.cfg.team_distance)
            # the actor runs on the distinct states of the unfinished episodes only; a finished
            # episode's action is ignored, so it gets 'stay' (the draws below do not depend on
            # the rows' probabilities, only on the tensor's shape)
            B, N, A = ot['action_mask'].shape
            run = np.flatnonzero(~env.done)
            groups = distinct_states(take_episodes(obs, run))
            rows = torch.from_numpy(run if groups is None else run[groups[0]])
            logits = self.actor(*actor_args({k: v[rows] for k, v in ot.items()}))
            probs = torch.zeros(B, N, A)
            probs[..., 0] = 1.0
            probs[torch.from_numpy(run)] = torch.softmax(logits, -1) if groups is None \
                else torch.softmax(logits, -1)[torch.from_numpy(groups[1])]
            explore = torch.from_numpy(prefix > len(steps))            # [B] still in the random prefix
            if explore.any():
                probs = torch.where(explore[:, None, None], self._explore_probs(obs, goals, probs), probs)
            a = torch.multinomial(probs.view(B * N, A), 1, generator=self.gen).view(B, N)
            if self.teacher is not None:   # on the true observation: a teacher is not structure-blind
                ot['teacher'] = torch.from_numpy(self.teacher.act(obs))
            obs, rew, _, info = env.step(a.numpy())
            r_info = np.zeros(B)
            for b, e, _ok in info['reveals']:
                r_info[b] += self.info_bits[e]
            ot['actions'] = a
            ot['live'] = live
            ot['learn'] = live & ~explore
            # the prefix's last step: its action is random but every later one is the actor's, so
            # its return is a sample of Q^pi(s, a) for an action the actor may never take
            ot['critic_row'] = live & torch.from_numpy(prefix <= len(steps) + 1)
            # learn_robot [B, N]: whose action the actor learns from; with explore_learn_followers
            # the teammates of a 'goal' explorer learn during the prefix too (and the critic sees it all)
            if self.cfg.explore_learn_followers:
                ot['learn_robot'] = live[:, None] & (~explore[:, None] | follower)
                ot['critic_row'] = live
            else:
                ot['learn_robot'] = ot['learn'][:, None].expand(B, N)
            ot['reward'] = torch.from_numpy(rew.astype(np.float32))
            ot['r_info'] = torch.from_numpy(r_info.astype(np.float32))
            ot['survival'] = torch.from_numpy(info['survival'].astype(np.float32)) if 'survival' in info \
                else torch.ones(B)
            steps.append(ot)
        self.episodes_done += self.cfg.batch_episodes
        out = {k: torch.stack([s[k] for s in steps]) for k in steps[0]}
        # alive [S, B]: P(the step is reached uncaught) -- 1 on live steps unless expected_capture
        surv = out['survival']
        out['alive'] = torch.cumprod(torch.cat([torch.ones(1, env.B), surv[:-1]]), 0) * out['live']
        if self.cfg.expected_capture:   # E[capture time] of each episode (its edges, its moves)
            out['capture_time'] = out['alive'].sum(0)
        else:
            out['capture_time'] = torch.from_numpy(env.capture_time.astype(np.float32))
        return out

    # ---- learning -------------------------------------------------------
    @staticmethod
    def _flat(ro: Dict[str, torch.Tensor], idx: torch.Tensor):
        """Rows ``idx`` of the flattened ``[S*B]`` grid (the live transitions only)."""
        keys = ('team_feat', 'adj', 'lr_adj', 'positions', 'action_nodes', 't', 'self_feat',
                'action_mask', 'actions', 'alive', 'act_dist', 'belief', 'act_feat', 'teacher', 'learn_robot')
        return {k: ro[k].flatten(0, 1)[idx] for k in keys if k in ro}

    @staticmethod
    def _coord(f):
        return (f['act_dist'], f['belief']) if 'act_dist' in f else None

    def _critic_q(self, critic, f):
        return critic.q_value(f['team_feat'], f['adj'], f['lr_adj'], f['positions'], f['action_nodes'],
                              f['t'], f['actions'], coord=self._coord(f))

    def td_targets(self, ro, f, idx) -> torch.Tensor:
        """TD targets of the critic rows ``idx`` (Eq. 9, or TD(lambda) with ``td_lambda > 0``).
        A critic row is never followed by a prefix row, so the bootstrap rows are in ``idx``."""
        cfg = self.cfg
        S, B = ro['live'].shape
        live = ro['live'].float()
        r = cfg.reward_scale * (ro['reward'] + cfg.lambda_info * ro['r_info']) * live
        with torch.no_grad():
            q = torch.zeros(S * B)
            q[idx] = self._critic_q(self.target, f)
            q = q.view(S, B)
        cont = torch.zeros(S, B)
        cont[:-1] = live[1:]                          # next state exists and is not terminal
        cont = cont * ro['survival']                  # and the target was not caught (expected_capture)
        boot = torch.zeros(S, B)
        boot[:-1] = q[1:]
        if cfg.td_lambda <= 0:
            y = r + cfg.gamma * cont * boot
        else:
            y = torch.zeros(S, B)
            g = torch.zeros(B)
            for t in range(S - 1, -1, -1):
                g = r[t] + cfg.gamma * cont[t] * ((1 - cfg.td_lambda) * boot[t] + cfg.td_lambda * g)
                y[t] = g
        return y.flatten()[idx]

    def update(self, k: int) -> Dict[str, float]:
        cfg = self.cfg
        ro = self.rollout()
        idx = ro['critic_row'].flatten().nonzero().squeeze(-1)
        f = self._flat(ro, idx)
        # ---- critic (target computed once per update from the Polyak target critic)
        y = self.td_targets(ro, f, idx)
        c_loss, wc = torch.tensor(0.0), self.group.weight(len(idx))   # wc: this process's share of the rows
        for _ in range(cfg.critic_steps):
            q = self._critic_q(self.critic, f)
            c_loss = ((q - y) ** 2).mean()
            self._step(self.opt_c, self.critic, c_loss * wc)
        with torch.no_grad():
            for pt, p in zip(self.target.parameters(), self.critic.parameters()):
                pt.lerp_(p, cfg.target_tau)
        stats = {'critic_loss': float(c_loss.detach()), 'capture_time': float(self.group.mean(ro['capture_time'])),
                 'env_steps': int(self.group.sum(ro['live'].sum()))}
        bc = cfg.imitation_coef(k)
        if k < cfg.critic_warmup and bc == 0:
            return stats
        # ---- actor (its own steps only: a prefix action was not drawn from pi)
        sel = f['learn_robot'].any(-1)
        if not sel.all():
            f = {kk: v[sel] for kk, v in f.items()}
            y = y[sel]
        beta = cfg.beta(k)
        for g in self.opt_a.param_groups:
            g['lr'] = g['initial_lr'] * cfg.actor_lr_scale(k)
        wa = self.group.weight(len(f['actions']))                             # share of the actor's rows
        logits = self.actor(*actor_args(f))
        logp = torch.log_softmax(logits, -1)                                   # [SB, N, A]
        with torch.no_grad():
            q_cf = self.critic.counterfactual_q(f['team_feat'], f['adj'], f['lr_adj'], f['positions'],
                                                f['action_nodes'], f['t'], f['actions'], coord=self._coord(f))
            q_a = q_cf.gather(-1, f['actions'].unsqueeze(-1)).squeeze(-1)     # [SB, N]
            m = torch.ones_like(q_a, dtype=torch.bool)
            if cfg.counterfactual:
                adv = q_a - counterfactual_baseline(q_cf, logp)
                std = self.group.std(adv[m])
                stats['adv_std'] = float(std)        # before normalisation: how much the critic ranks
                if cfg.normalize_adv:
                    adv = (adv - self.group.mean(adv[m])) / (std + 1e-6)
            else:
                adv = q_a
                if cfg.normalize_adv:
                    adv = adv / (self.group.std(adv[m]) + 1e-6)
        w = None
        if cfg.expected_capture:   # each step counts with the probability that it is reached
            w = (f['alive'] / self.group.mean(f['alive']).clamp_min(1e-9)).unsqueeze(-1)
        if not f['learn_robot'].all():   # a prefix explorer's own (non-actor) action is not learned from
            lr_ = f['learn_robot'].float()
            w = lr_ if w is None else w * lr_
        # the policy gradient waits for the critic's warm-up; imitation (if on) does not
        a_loss = actor_loss(logp, f['actions'], adv, beta, w) \
            * float(k >= cfg.critic_warmup) * wa
        if bc > 0:
            ce, wd = (self._imitation_ce(logp, f), wa) if self.demo is None else self._demo_ce()
            a_loss = a_loss + bc * ce * wd
            stats['imitation_ce'] = float(ce.detach())   # before this update's steps
        if self.anchor is not None:
            kl = anchor_kl(self.anchor(*actor_args(f)), logp, f['action_mask'])
            a_loss = a_loss + cfg.anchor_kl * kl * wa
            stats['anchor_kl'] = float(kl.detach())
        self._step(self.opt_a, self.actor, a_loss)
        for _ in range(cfg.imitation_steps if bc > 0 else 0):   # supervised steps: the batch can be reused
            ce, wd = self._demo_ce(f)
            self._step(self.opt_a, self.actor, bc * ce * wd)
        with torch.no_grad():
            ent = masked_entropy(logp, f['action_mask']).mean()
        stats.update(actor_loss=float(a_loss.detach()), beta=beta, entropy=float(ent))
        return stats

    def pretrain(self) -> Optional[float]:
        """``imitation_pretrain_steps`` cross-entropy steps on the demonstrations (behaviour cloning)
        before any rollout, then ``dagger_rounds`` times: the MILP labels the states of the cloned
        actor's own greedy episodes, the rows join the demonstrations, and as many cloning steps
        follow. Returns the last step's cross-entropy (None when there are none)."""
        ce = None
        for r in range(1 + self.cfg.dagger_rounds if self.cfg.imitation_pretrain_steps else 0):
            if r:
                self.add_demonstrations(self.milp, driver=self.policy(), round_=r)
            ce = self.cloning_steps(self.cfg.imitation_pretrain_steps)
        if self.cfg.anchor_kl > 0:
            self.anchor = copy.deepcopy(self.actor).requires_grad_(False)
        return ce

    def add_demonstrations(self, teacher, driver=None, round_: int = 0) -> None:
        """Add the rows of :meth:`demonstrations` to the demonstration set (DAgger)."""
        new = self.demonstrations(teacher, driver=driver, round_=round_)
        self.demo = new if self.demo is None else {k: torch.cat([self.demo[k], new[k]]) for k in self.demo}

    @torch.no_grad()
    def demo_accuracy(self, max_rows: int = 4096, chunk: int = 512) -> float:
        """Share of the robots' decisions in (up to ``max_rows``, evenly spread) demonstration rows
        where the greedy actor takes the teacher's action: how closely the clone fits its teacher."""
        R = len(self.demo['teacher'])
        idx = torch.linspace(0, R - 1, min(R, max_rows)).long()
        hit = 0
        for s in range(0, len(idx), chunk):
            mb = {k: v[idx[s:s + chunk]] for k, v in self.demo.items()}
            hit += int((self.actor(*actor_args(mb)).argmax(-1) == mb['teacher']).sum())
        return hit / (len(idx) * self.demo['teacher'].shape[1])

    def cloning_steps(self, steps: int, anchor: Optional[nn.Module] = None,
                      anchor_weight: float = 0.0) -> Optional[float]:
        """``steps`` cross-entropy-only actor steps on random rows of the demonstration set;
        returns the last step's cross-entropy (None for 0 steps). With a frozen ``anchor`` actor and
        ``anchor_weight`` > 0 each step adds ``anchor_weight`` x KL(anchor || actor) on the same rows
        (:func:`anchor_kl`), so the labels move the actor only where they pay for leaving the anchor."""
        ce = None
        for _ in range(steps):
            logp, mb = self._demo_batch()
            loss = self._imitation_ce(logp, mb)
            ce = float(loss.detach())
            if anchor is not None and anchor_weight > 0:   # a frozen actor, as self.anchor in update()
                loss = loss + anchor_weight * anchor_kl(anchor(*actor_args(mb)), logp, mb['action_mask'])
            self._step(self.opt_a, self.actor, loss * self.group.weight(len(mb['teacher'])))
        return ce

    def _demo_batch(self, f=None):
        """``(logp [R, N, A], rows)`` of ``imitation_rows`` random rows of the demonstrations (or of
        the rollout rows ``f`` when the teacher labelled the actor's own states)."""
        src = self.demo if self.demo is not None else f
        rows = torch.randperm(len(src['teacher']), generator=self.gen)[:self.cfg.imitation_rows]
        mb = {kk: v[rows] for kk, v in src.items()}
        return torch.log_softmax(self.actor(*actor_args(mb)), -1), mb

    def _imitation_ce(self, logp: torch.Tensor, f) -> torch.Tensor:
        """Mean cross-entropy of the teacher's actions under ``logp [R, N, A]`` (``imitation``)."""
        return -logp.gather(-1, f['teacher'].unsqueeze(-1)).mean()

    def _demo_ce(self, f=None):
        """``(cross-entropy, this process's share of the rows)`` on a :meth:`_demo_batch`."""
        logp, mb = self._demo_batch(f)
        return self._imitation_ce(logp, mb), self.group.weight(len(mb['teacher']))

    def _step(self, opt: torch.optim.Optimizer, module: nn.Module, loss: torch.Tensor) -> None:
        """One optimiser step of ``module`` on ``loss`` (gradients summed over the processes)."""
        opt.zero_grad()
        loss.backward()
        self.group.grads(module.parameters())
        nn.utils.clip_grad_norm_(module.parameters(), self.cfg.grad_clip)
        opt.step()

    def policy(self) -> LearnedPolicy:
        return LearnedPolicy(self.actor, self.static, self.cfg.structure_blind)


def train(cfg: TrainConfig, topo, progress: bool = True, log=print) -> dict:
    """Run training; returns ``{'trainer', 'best_state', 'best_eval', 'curve', 'wall_time', 'updates_run',
    'git_commit'}`` (the commit of the code when training started)."""
    limit_threads(max(1, cfg.threads))
    # the wall budget is measured on a clock that a system-time change does not move
    t0, commit = time.monotonic(), git_commit()     # the code that trains, not the checkout at save time
    with Processes(cfg, topo) as procs:        # workers > 1: the other training processes
        out = _train_loop(cfg, topo, procs.group, t0, progress, log)
    out['wall_time'] = time.monotonic() - t0
    out['git_commit'] = commit
    return out


def _cut_text(cut: int, cfg: TrainConfig) -> str:
    return (f'stopped at team step {cut} of the episodes: {100 * DEMO_BUDGET_SHARE:.0f} % of max_minutes '
            f'= {cfg.max_minutes:g} min used')


def _train_loop(cfg: TrainConfig, topo, group: Group, t0: float, progress: bool, log) -> dict:
    """:func:`train` in process 0 of ``group``: its updates, evaluations and best checkpoint."""
    if cfg.imitation == 'milp':    # minutes on a large map, before the first update: say what runs
        log(f'stage-train: MILP demonstrations: {cfg.imitation_demo_episodes} greedy episodes of the '
            f'receding-horizon MILP (h = {cfg.milp_horizon}, at most {cfg.milp_time_limit:g} s per solve)')
    tr = Trainer(cfg, topo, group)
    if tr.milp is not None:
        st = tr.milp.stats
        cut = tr.demo_steps_cut[0]
        # the solves stop at a wall-clock limit: on a loaded machine the teacher is weaker, and this says so
        log(f'stage-train: {len(tr.demo["teacher"])} demonstration rows from {st.solves} MILP solves '
            f'({st.cache_hits} states answered from the solution cache; {st.time_limited} solves stopped at the '
            f'{cfg.milp_time_limit:g} s limit, {st.fallbacks} without an incumbent)'
            + (f' in process 0 of {group.world}' if group.world > 1 else '') + f', wall {time.monotonic() - t0:.0f} s'
            + (f'; {_cut_text(cut, cfg)}' if cut is not None else ''))
    eval_seed = cfg.eval_seed()
    curve = []
    best_state, best = None, None
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=cfg.updates, desc='stage-train', unit='upd', file=sys.stderr)

    last: Dict[str, float] = {}        # the latest update's stats, for the evaluation's log line

    def do_eval(k):
        nonlocal best_state, best
        ev = evaluate(topo, tr.policy(), cfg.eval_episodes, eval_seed, batch=min(cfg.eval_episodes, 1000))
        tr.actor.train()
        curve.append({'update': k, 'episodes': tr.episodes_done, 'mean_capture_time': ev.mean_capture_time,
                      'ci95': ev.ci95, 'wall_s': time.monotonic() - t0})
        if best is None or ev.mean_capture_time < best.mean_capture_time - 1e-9:
            best, best_state = ev, copy.deepcopy(tr.actor.state_dict())
        if bar is None:
            log(f'update {k}: episodes {tr.episodes_done}, greedy mean capture time {ev.mean_capture_time:.3f} '
                f'(capture rate {ev.capture_rate:.3f}), wall {time.monotonic() - t0:.0f} s'
                + ''.join(f', {name} {last[key]:.3g}' for key, name in
                          (('entropy', 'entropy'), ('adv_std', 'advantage std'), ('critic_loss', 'critic loss'))
                          if key in last))
        return ev

    ce = tr.pretrain()
    if ce is not None:
        tr.clone_accuracy = tr.demo_accuracy()
        log(f'stage-train: {cfg.imitation_pretrain_steps} behaviour-cloning steps x {1 + cfg.dagger_rounds} '
            f'(dagger_rounds {cfg.dagger_rounds}) on {len(tr.demo["teacher"])} demonstration rows '
            + (f'in process 0 of {group.world} ' if group.world > 1 else '')
            + f'(cross-entropy {ce:.3f}; the clone takes the teacher\'s action in {100 * tr.clone_accuracy:.1f} % '
              f'of its decisions'
            + (f', below {100 * CLONE_FIT:.0f} %: it has not fit its teacher yet, more imitation_pretrain_steps '
               f'would' if tr.clone_accuracy < CLONE_FIT else '')
            + f'), wall {time.monotonic() - t0:.0f} s'
            + ''.join(f'; DAgger round {r}: {_cut_text(c, cfg)}'
                      for r, c in enumerate(tr.demo_steps_cut[1:], 1) if c is not None))
    do_eval(0)
    k = 0
    for k in range(cfg.updates):
        group.go()                             # the other processes run this update too
        st = tr.update(k)
        last.update(st)
        if (k + 1) % cfg.eval_every == 0 or k + 1 == cfg.updates:
            ev = do_eval(k + 1)
            st['greedy'] = ev.mean_capture_time
        if bar is not None:
            bar.update(1)
            bar.set_postfix({kk: f'{v:.3g}' for kk, v in st.items() if kk in ('capture_time', 'greedy', 'entropy', 'critic_loss')})
        if (time.monotonic() - t0) / 60 > cfg.max_minutes:
            if (k + 1) % cfg.eval_every:
                do_eval(k + 1)
            log(f'stage-train: stopping after {k + 1} updates (max_minutes={cfg.max_minutes})')
            break
    if bar is not None:
        bar.close()
    group.finish(tr.actor, tr.critic)          # the other processes stop; their models must equal ours
    tr.actor.load_state_dict(best_state)
    return {'trainer': tr, 'best_state': best_state, 'best_eval': best, 'curve': curve, 'updates_run': k + 1}


def teacher_record(tr: Trainer) -> Optional[dict]:
    """What a model card keeps of the MILP teacher's demonstrations (None without them): rows, solves,
    cache hits, solves stopped at the time limit, fallbacks (no incumbent), seconds solving, and where
    the wall budget cut each set (:meth:`Trainer.demonstrations`)."""
    if tr.milp is None:
        return None
    st = tr.milp.stats
    return {'rows': int(len(tr.demo['teacher'])), 'solves': st.solves, 'cache_hits': st.cache_hits,
            'time_limited': st.time_limited, 'fallbacks': st.fallbacks, 'solve_seconds': round(st.seconds, 1),
            'steps_cut': list(tr.demo_steps_cut), 'clone_accuracy': tr.clone_accuracy}


def card_extra(res: dict) -> dict:
    """The model-card fields of a :func:`train` result that every caller stores."""
    tr = res['trainer']
    out = {'updates_run': res['updates_run'], 'episodes_trained': tr.episodes_done, 'git_commit': res['git_commit']}
    teacher = teacher_record(tr)
    if teacher is not None:
        out['teacher'] = teacher
    return out
