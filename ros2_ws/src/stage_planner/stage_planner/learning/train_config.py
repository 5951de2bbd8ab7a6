"""``TrainConfig``: every knob of ``stage-train`` (one documented field each, CleanRL style).

Precedence: dataclass defaults < ``--config FILE.yaml`` (keys = field names) < CLI flags.
``ablation`` is a shortcut that sets the module flags (applied after the YAML, before the
explicit CLI flags), see :data:`ABLATIONS`. Derived values (beta schedule, total episodes) are
computed by methods, never stored twice.
"""
from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, fields
from typing import Optional

from topo_map.loader import ScenarioOverrides, override_flags

ABLATIONS = {
    'none': {},
    'no_bi_scale': {'bi_scale': False},            # per-node MLP encoder, no GAT (encoder.py)
    'no_long_range': {'long_range': False},        # local GAT only
    'no_counterfactual': {'counterfactual': False},  # advantage = raw Q_tot (no Eq. 10 baseline)
    'no_entropy': {'entropy_reg': False},          # beta = 0 (Eq. 11 instead of Eq. 13)
    'structure_blind': {'structure_blind': True},  # CE-PG-like: prior topology only, no reveals
}


class ConfigError(ValueError):
    """Bad config value or file; ``str`` is one line."""


def field_help() -> dict:
    """``{field name: its one-line doc}``: the comment beside each :class:`TrainConfig` field and
    its continuation lines, read from this module's source so the docs live in one place (the
    ``stage-train`` flags' help text)."""
    import inspect
    import re
    docs, last = {}, None
    for line in inspect.getsource(TrainConfig).splitlines():
        m = re.match(r'^    (\w+): [^=]+=.*?#\s?(.*)$', line)
        if m:
            last = m.group(1)
            docs[last] = m.group(2).strip()
            continue
        c = re.match(r'^\s{8,}#\s?(.*)$', line)
        if c and last is not None:
            docs[last] += ' ' + c.group(1).strip()
        else:
            last = None
    return docs


@dataclass
class TrainConfig:
    # ---- problem
    map: str = 'simple_case'          # map name (shipped) or YAML path
    passable_prob: Optional[float] = None  # override every vulnerable edge's prior (None: map's)
    num_robots: Optional[int] = None  # team-size override (None: the map's scenario)
    horizon: Optional[int] = None     # horizon T override (None: the map's scenario)
    seed: int = 0                     # seeds torch, the env and the evaluation
    # ---- budget
    updates: int = 300                # actor/critic update rounds (one rollout batch each)
    batch_episodes: int = 64          # B: episodes rolled out together per update
    max_minutes: float = 10.0         # stop early (keeping the best checkpoint) after this wall time (MILP demonstrations: at most half of it)
    threads: int = 1                  # threads of torch and numpy's BLAS (1 leaves the other cores to parallel runs)
    workers: int = 1                  # training processes (data-parallel: each rolls out its share of the batch_episodes,
                                      # gradients summed; learning/parallel.py); 1: this process only
    # ---- optimisation
    lr_actor: float = 1e-3            # alpha_a: actor head + time embedding
    lr_critic: float = 1e-3           # alpha_c: critic head f_phi + time embedding
    lr_encoder: float = 1e-3          # alpha_g: both bi-scale encoders (xi^a, xi^c)
    grad_clip: float = 1.0            # max global grad norm per optimiser step
    gamma: float = 1.0                # discount (1: finite horizon, t is in the state)
    reward_scale: float = 0.1         # r~ is multiplied by this before learning (Q ~ O(1))
    lambda_info: float = 0.05         # lambda: weight of r_info in r~ = r + lambda r_info
    expected_capture: bool = False    # Rao-Blackwellised rollouts: the target is never sampled into a capture; each step's
                                      # continuation is P(not caught) from the target's posterior propagated on the true graph (exact for any motion)
    # ---- critic (Eq. 9)
    critic_steps: int = 2             # critic gradient steps per update (each on the full batch)
    td_lambda: float = 0.8            # 0: one-step TD (Eq. 9, SARSA next action); >0: TD(lambda) target (faster value propagation)
    target_tau: float = 0.1           # Polyak rate of the target critic used in the TD target
    critic_warmup: int = 5            # updates at the start that train the critic only
    # ---- actor (Eqs. 10-13)
    counterfactual: bool = True       # Eq. 10 baseline; False: A = Q_tot(s, a) (no baseline)
    entropy_reg: bool = True          # Eq. 13 term -beta log pi; False: beta = 0
    beta_start: float = 0.5           # entropy coefficient at update 0 (advantages are standardised)
    beta_end: float = 0.02            # entropy coefficient after the anneal
    entropy_anneal: bool = True       # linear anneal beta_start -> beta_end; False: beta_start always
    anneal_fraction: float = 0.9      # fraction of the updates over which beta is annealed
    normalize_adv: bool = True        # standardise advantages over the batch
    # ---- exploration
    explore_frac: float = 0.0         # fraction of each batch's episodes that begin with a uniform-random prefix (exploring starts; 0: off)
    explore_mode: str = 'uniform'     # prefix actions: 'uniform' random valid actions, or 'goal' (a robot w.p. 1/2 walks a shortest path to a random node, the others follow the actor)
    explore_max_steps: int = 6        # such a prefix lasts 1..explore_max_steps steps (uniform); those steps are not learned from
    explore_learn_followers: bool = False  # 'goal' mode: the explorer's teammates (acting from the actor) ARE learned from during
                                      # the prefix, and the critic trains on every prefix step (what to do while a teammate detours)
    imitation: Optional[str] = None   # teacher planner whose actions the actor also learns by cross-entropy; None: off.
                                      # 'optimistic' | 'conservative' (stage_planner.planners.baselines): its action in every state the actor's
                                      # rollouts visit (DAgger-style); 'milp': its actions in its own greedy episodes (too slow for every state)
    imitation_demo_episodes: int = 256  # 'milp': greedy teacher episodes whose states make the demonstration set
    milp_horizon: int = 8             # 'milp' teacher: planning steps per solve (MilpConfig.horizon)
    milp_time_limit: float = 1.0      # 'milp' teacher: seconds per HiGHS solve (MilpConfig.time_limit)
    imitation_weight: float = 1.0     # weight of that cross-entropy at update 0 (it then decays linearly)
    imitation_updates: int = 20       # updates over which the imitation weight decays linearly to 0 (a count, not a fraction:
                                      # a max_minutes budget then still gets the whole imitation phase)
    imitation_steps: int = 0          # extra cross-entropy-only actor steps per update on the same batch while the weight is > 0
    imitation_rows: int = 512         # rows (state, robot team) drawn at random for each of those extra steps
    imitation_pretrain_steps: int = 0  # 'milp': cross-entropy-only actor steps on the demonstrations before the first
                                      # rollout (behaviour cloning: the policy gradient starts from the teacher's policy)
    dagger_rounds: int = 0            # after that cloning: rounds of MILP labels on the states of the cloned actor's own
                                      # greedy episodes (imitation_demo_episodes each, DAgger), each followed by
                                      # imitation_pretrain_steps more cloning steps on all rows so far
    anchor_kl: float = 0.0            # weight of KL(pi_cloned || pi) on the rollout states in every actor step after
                                      # behaviour cloning (pi_cloned: a frozen copy of the actor when cloning ended); 0: off
    actor_lr_after_imitation: float = 1.0  # multiplies the actor's learning rates (head and encoder) from the first update
                                      # whose imitation weight is 0 (smaller steps once the policy gradient alone moves it); 1: off
    # ---- model
    team_distance: bool = False       # coordination features: the team's expected distance to the target after each
                                      # (own / joint) action, fed to the actor head and to f_phi (stage_planner/coordination.py)
    hidden: int = 32                  # node embedding width H
    heads: int = 2                    # attention heads (2: half the attention cost of 4, same result on simple_case)
    k_hops: int = 2                   # local GAT layers
    time_dim: int = 16                # psi(t) width
    head_hidden: int = 64             # actor logit MLP width (critic uses 2x)
    bi_scale: bool = True             # False: MLP node encoder (ablation "no bi-scale GAT encoder")
    long_range: bool = True           # False: local GAT only (ablation "no long-range GAT")
    structure_blind: bool = False     # CE-PG-like baseline: observation shows the prior topology only
    ablation: str = 'none'            # none | no_bi_scale | no_long_range | no_counterfactual | no_entropy | structure_blind
    # ---- distillation (learning/distill.py: after the policy gradient, on the kept actor)
    distill_rounds: int = 0           # DAgger rounds of the rollout lookahead over the trained actor (the fixed teacher)
                                      # distilled back into it; the best round on the validation list is kept; 0: off
    distill_samples: int = 16         # lookahead graphs per candidate move (16: every outcome of up to 4 unknown edges)
    distill_min_gain: float = 0.05    # the teacher leaves the trained actor's move only for a gain above this (moves)
    distill_demo_episodes: int = 128  # greedy episodes of the current actor whose states the teacher labels, per round
    distill_steps: int = 50           # cross-entropy steps after each round, on all rows so far (imitation_rows each)
    distill_lr: float = 1e-4          # actor learning rate (head and encoder) while distilling
    distill_anchor_kl: float = 1.0    # weight of KL(trained actor || actor) on the same rows in every step (0: none)
    distill_val_episodes: int = 1000  # episodes of the validation list that selects the round kept
    distill_val_seed: int = 11        # that list's evaluation seed (neither a training evaluation's nor the benchmark's)
    distill_seed: int = 0             # seeds the distillation's demonstration episodes, lookahead draws and row sampling
    # ---- evaluation
    eval_every: int = 20              # greedy evaluation every K updates (best checkpoint kept)
    eval_episodes: int = 1000         # episodes per periodic greedy evaluation
    final_eval_episodes: int = 10000  # episodes of the final evaluation recorded in the model card

    # ------------------------------------------------------------ derived
    def beta(self, update: int) -> float:
        """Entropy coefficient at ``update`` (0 if entropy_reg is off)."""
        if not self.entropy_reg:
            return 0.0
        if not self.entropy_anneal:
            return self.beta_start
        span = max(1, int(self.anneal_fraction * self.updates))
        f = min(1.0, update / span)
        return self.beta_start + f * (self.beta_end - self.beta_start)

    def imitation_coef(self, update: int) -> float:
        """Weight of the imitation cross-entropy at ``update`` (0 when ``imitation`` is off)."""
        if self.imitation is None:
            return 0.0
        return self.imitation_weight * max(0.0, 1.0 - update / max(1, self.imitation_updates))

    def actor_lr_scale(self, update: int) -> float:
        """Factor on the actor's learning rates at ``update``: ``actor_lr_after_imitation`` once an
        imitation phase has ended, else 1."""
        ended = self.imitation is not None and self.imitation_coef(update) == 0.0
        return self.actor_lr_after_imitation if ended else 1.0

    def total_episodes(self) -> int:
        return self.updates * self.batch_episodes

    def eval_seed(self) -> int:
        """Evaluation seed of the periodic greedy evaluations (the same episodes every time)."""
        return 10_000 + self.seed

    def final_eval_seed(self) -> int:
        """Evaluation seed of the model card's final evaluation (episodes not used for selection)."""
        return 20_000 + self.seed

    def to_dict(self) -> dict:
        return asdict(self)

    def trained_like(self, recorded: dict) -> bool:
        """True when ``recorded`` (a model card's ``train_config``) trains as this config does: the
        fields both know are equal (a field added later, with a default that keeps the old behaviour,
        or one deleted since, changes nothing), except the map (named by a path, however spelled) and
        the distillation's settings (a stage after training, checked on its own)."""
        import json
        want = json.loads(json.dumps(asdict(self)))
        shared = (set(recorded) & set(want)) - {'map'} - {k for k in want if k.startswith('distill_')}
        return bool(shared) and all(recorded[k] == want[k] for k in shared)

    def map_argv(self) -> list:
        """``--map`` and the scenario-override flags that load this config's map (for commands)."""
        return ['--map', self.map, *override_flags(ScenarioOverrides(self.passable_prob, self.num_robots, self.horizon))]

    # ------------------------------------------------------------ construction
    def apply_ablation(self) -> 'TrainConfig':
        if self.ablation not in ABLATIONS:
            raise ConfigError(f'unknown ablation {self.ablation!r} (choose from {", ".join(ABLATIONS)})')
        return dataclasses.replace(self, **ABLATIONS[self.ablation])

    def validate(self) -> 'TrainConfig':
        checks = [
            (self.updates >= 1, 'updates must be >= 1'),
            (self.batch_episodes >= 1, 'batch_episodes must be >= 1'),
            (1 <= self.workers <= self.batch_episodes, 'workers must be >= 1 and <= batch_episodes'),
            (self.imitation != 'milp' or self.workers <= self.imitation_demo_episodes,
             'workers must be <= imitation_demo_episodes (each worker labels its share)'),
            (self.passable_prob is None or 0.0 <= self.passable_prob <= 1.0, 'passable_prob must be in [0, 1]'),
            (self.num_robots is None or self.num_robots >= 1, 'num_robots must be >= 1 or null'),
            (self.horizon is None or self.horizon >= 1, 'horizon must be >= 1 or null'),
            (0.0 < self.gamma <= 1.0, 'gamma must be in (0, 1]'),
            (0.0 <= self.td_lambda <= 1.0, 'td_lambda must be in [0, 1]'),
            (0.0 < self.target_tau <= 1.0, 'target_tau must be in (0, 1]'),
            (0.0 <= self.explore_frac <= 1.0, 'explore_frac must be in [0, 1]'),
            (self.explore_max_steps >= 1, 'explore_max_steps must be >= 1'),
            (self.imitation in (None, 'optimistic', 'conservative', 'milp'),
             "imitation must be 'optimistic', 'conservative', 'milp' or null"),
            (self.imitation_demo_episodes >= 1 and self.milp_horizon >= 1 and self.milp_time_limit > 0,
             'imitation_demo_episodes and milp_horizon must be >= 1, milp_time_limit > 0'),
            (self.imitation_weight >= 0.0, 'imitation_weight must be >= 0'),
            (self.imitation_steps >= 0, 'imitation_steps must be >= 0'),
            (self.imitation_pretrain_steps >= 0, 'imitation_pretrain_steps must be >= 0'),
            (self.imitation_pretrain_steps == 0 or self.imitation == 'milp',
             "imitation_pretrain_steps needs imitation: milp (the demonstrations it clones)"),
            (self.dagger_rounds >= 0, 'dagger_rounds must be >= 0'),
            (self.anchor_kl >= 0, 'anchor_kl must be >= 0'),
            (self.actor_lr_after_imitation > 0, 'actor_lr_after_imitation must be > 0'),
            (self.anchor_kl == 0 or self.imitation_pretrain_steps > 0,
             'anchor_kl needs imitation_pretrain_steps > 0 (and imitation: milp): it anchors to the cloned actor'),
            (self.dagger_rounds == 0 or self.imitation_pretrain_steps > 0,
             'dagger_rounds needs imitation_pretrain_steps > 0 (and imitation: milp): it relabels the cloned actor'),
            (self.imitation_updates >= 1 and self.imitation_rows >= 1, 'imitation_updates and imitation_rows must be >= 1'),
            (self.hidden % self.heads == 0, 'hidden must be divisible by heads'),
            (self.explore_mode in ('uniform', 'goal'), "explore_mode must be 'uniform' or 'goal'"),
            (self.ablation in ABLATIONS, f'ablation must be one of {", ".join(ABLATIONS)}'),
            (min(self.lr_actor, self.lr_critic, self.lr_encoder) > 0, 'learning rates must be > 0'),
            (self.eval_every >= 1 and self.eval_episodes >= 1, 'eval_every and eval_episodes must be >= 1'),
            (self.distill_rounds >= 0, 'distill_rounds must be >= 0'),
            (min(self.distill_samples, self.distill_demo_episodes, self.distill_val_episodes) >= 1
             and self.distill_steps >= 0,
             'distill_samples, distill_demo_episodes and distill_val_episodes must be >= 1, distill_steps >= 0'),
            (self.distill_lr > 0, 'distill_lr must be > 0'),
            (self.distill_min_gain >= 0 and self.distill_anchor_kl >= 0, 'distill_min_gain and distill_anchor_kl must be >= 0'),
        ]
        for ok, msg in checks:
            if not ok:
                raise ConfigError(f'config: {msg}')
        return self

    @staticmethod
    def from_card(card: dict, source: str = 'model card') -> 'TrainConfig':
        """The training config a model card records (``card['train_config']``), its fields deleted
        since left out (the others keep their defaults, which keep the old behaviour)."""
        known = {f.name for f in fields(TrainConfig)}
        return TrainConfig.from_dict({k: v for k, v in (card.get('train_config') or {}).items() if k in known},
                                     source=source)

    @staticmethod
    def from_yaml(path: str, base: Optional['TrainConfig'] = None) -> 'TrainConfig':
        import yaml
        try:
            with open(path, 'r', encoding='utf-8') as f:
                data = yaml.safe_load(f) or {}
        except OSError as e:
            raise ConfigError(f'{path}: cannot read: {e.strerror}') from None
        except yaml.YAMLError as e:
            raise ConfigError(f'{path}: not valid YAML ({str(e).splitlines()[0]})') from None
        if not isinstance(data, dict):
            raise ConfigError(f'{path}: top level must be a mapping of TrainConfig fields')
        return TrainConfig.from_dict(data, base, source=path)

    @staticmethod
    def from_dict(data: dict, base: Optional['TrainConfig'] = None, source: str = 'config') -> 'TrainConfig':
        base = base or TrainConfig()
        known = {f.name: f for f in fields(TrainConfig)}
        vals = {}
        for k, v in data.items():
            if k not in known:
                raise ConfigError(f'{source}: unknown field {k!r}')
            default = getattr(base, k)
            if isinstance(default, bool) and not isinstance(v, bool):
                raise ConfigError(f'{source}: {k} must be true/false, got {v!r}')
            if known[k].type == 'Optional[int]' and v is not None and (
                    isinstance(v, bool) or not isinstance(v, int)):
                raise ConfigError(f'{source}: {k} must be an integer or null, got {v!r}')
            if known[k].type == 'Optional[float]' and v is not None and (
                    isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ConfigError(f'{source}: {k} must be a number or null, got {v!r}')
            if isinstance(default, (int, float)) and not isinstance(default, bool) and v is not None:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ConfigError(f'{source}: {k} must be a number, got {v!r}')
                v = type(default)(v) if not (isinstance(default, int) and isinstance(v, float) and v != int(v)) else v
            vals[k] = v
        return dataclasses.replace(base, **vals)
