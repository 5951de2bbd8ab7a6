"""Lookahead distillation: the recipe's last stage, after the policy gradient.

The rollout lookahead over the trained actor (:class:`stage_planner.planners.lookahead.LookaheadPolicy`,
``distill_samples`` graphs per candidate move) is a policy-improvement step of that actor, but it
costs ``O(moves x samples x T)`` actor calls per decision. This stage moves that improvement back
into the actor (DAgger): each of ``distill_rounds`` rounds, the current actor plays
``distill_demo_episodes`` greedy episodes, the lookahead over the ORIGINAL actor (a fixed teacher)
labels every state they visit, the rows join the set, and ``distill_steps`` cross-entropy steps
(plus ``distill_anchor_kl`` x KL(original || actor) on the same rows, so a label moves the actor
only where it pays for leaving the original) train the actor. After each round the greedy actor is
scored on a validation list (``distill_val_seed``: not a training evaluation's seed, not the
benchmark's) and the best round is kept; round 0 is the original, so the stage never returns a
worse actor on that list.

Deterministic for a config: no wall-time budget cuts the labelling (unlike the MILP
demonstrations of the imitation phase).
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import fields
from typing import Callable, Optional

from stage_planner.core.evaluate import evaluate
from stage_planner.learning.actor import Actor
from stage_planner.learning.train_config import TrainConfig

VAL_BATCH = 50   # episodes per batch of the validation list (part of the list's definition)
DISTILL_FIELDS = tuple(f.name for f in fields(TrainConfig) if f.name.startswith('distill_'))


def distill_settings(cfg: TrainConfig) -> dict:
    """``{distill_* field: value}`` plus ``imitation_rows`` (the rows per step): what makes a
    distillation, as recorded in a model card and compared when one is reused."""
    return {**{k: getattr(cfg, k) for k in DISTILL_FIELDS}, 'imitation_rows': cfg.imitation_rows}


def student_config(cfg: TrainConfig) -> TrainConfig:
    """The config of the trainer that holds the student: the training config with the
    distillation's seed, learning rate and demonstration count (and no imitation teacher)."""
    return TrainConfig.from_dict({'seed': cfg.distill_seed, 'imitation': None,
                                  'imitation_demo_episodes': cfg.distill_demo_episodes,
                                  'lr_actor': cfg.distill_lr, 'lr_encoder': cfg.distill_lr}, cfg)


def distill(cfg: TrainConfig, topo, actor: Actor, log: Callable[[str], None] = lambda s: None,
            state: Optional[dict] = None, on_round: Optional[Callable[[dict], None]] = None) -> dict:
    """Distil the lookahead over ``actor`` (trained with ``cfg`` on ``topo``) into a copy of it.

    Returns ``{'state_dict': the kept actor's weights, 'kept_round': 0..distill_rounds (0: the
    original), 'curve': [{'round', 'rows', 'val', 'wall_s'}], 'wall_s'}``. ``on_round(state)`` is
    called after each round with everything needed to go on (pass it back as ``state`` to resume an
    interrupted run: the result equals the uninterrupted one)."""
    from stage_planner.learning.learned_policy import LearnedPolicy
    from stage_planner.learning.train import Trainer
    from stage_planner.planners.lookahead import LookaheadPolicy
    t0 = time.time()
    tr = Trainer(student_config(cfg), topo)
    tr.demo_deadline = math.inf
    tr.actor.load_state_dict(actor.state_dict())
    anchor = copy.deepcopy(tr.actor).requires_grad_(False)                    # the original actor
    base = LearnedPolicy(copy.deepcopy(tr.actor), tr.static, cfg.structure_blind)
    teacher = LookaheadPolicy(topo, base, cfg.distill_samples, seed=cfg.distill_seed, min_gain=cfg.distill_min_gain)
    val = lambda: evaluate(topo, tr.policy(), cfg.distill_val_episodes, cfg.distill_val_seed,
                           VAL_BATCH).mean_capture_time
    if state is None:
        curve = [{'round': 0, 'rows': 0, 'val': val(), 'wall_s': time.time() - t0}]
        best = (curve[0]['val'], 0, copy.deepcopy(tr.actor.state_dict()))
        log(f'distill round 0 (the trained actor): validation {curve[0]["val"]:.3f}')
    else:
        curve, best = state['curve'], state['best']
        t0 -= curve[-1]['wall_s']
        tr.actor.load_state_dict(state['actor'])
        tr.opt_a.load_state_dict(state['opt'])
        tr.demo = state['demo']
        tr.gen.set_state(state['gen'])
        tr.np_rng.bit_generator.state = state['np_rng']
        log(f'distill: resuming after round {curve[-1]["round"]}')
    for r in range(curve[-1]['round'] + 1, cfg.distill_rounds + 1):
        tr.add_demonstrations(teacher, driver=tr.policy(), round_=r)
        tr.cloning_steps(cfg.distill_steps, anchor=anchor, anchor_weight=cfg.distill_anchor_kl)
        v = val()
        curve.append({'round': r, 'rows': int(len(tr.demo['teacher'])), 'val': v, 'wall_s': time.time() - t0})
        log(f'distill round {r}: {curve[-1]["rows"]} rows, validation {v:.3f} ({curve[-1]["wall_s"]:.0f} s)')
        if v < best[0]:
            best = (v, r, copy.deepcopy(tr.actor.state_dict()))
        if on_round is not None:
            on_round({'curve': curve, 'best': best, 'actor': tr.actor.state_dict(), 'opt': tr.opt_a.state_dict(),
                      'demo': tr.demo, 'gen': tr.gen.get_state(), 'np_rng': tr.np_rng.bit_generator.state})
    return {'state_dict': best[2], 'kept_round': best[1], 'curve': curve, 'wall_s': time.time() - t0}


def card_block(cfg: TrainConfig, res: dict, source_sha256: Optional[str] = None) -> dict:
    """The model card's ``distill`` entry: the settings, the kept round, the validation curve, the
    wall time, and (when the source is a file) the SHA-256 of the actor it started from."""
    out = {'settings': distill_settings(cfg), 'kept_round': res['kept_round'], 'curve': res['curve'],
           'wall_s': res['wall_s']}
    if source_sha256 is not None:
        out['source_sha256'] = source_sha256
    return out


def save_distilled(path: str, src: str, cfg: TrainConfig, topo, res: dict, eval_result: Optional[dict] = None) -> dict:
    """Write the distillation ``res`` of the checkpoint ``src`` to ``path`` (``.pt`` + card): the card
    is ``src``'s training record (its curve, wall time, extras) with ``cfg`` as the training config,
    the ``distill`` block (:func:`card_block`, naming ``src``'s SHA-256) and ``policy_gradient``
    (where the policy-gradient checkpoint is and what it cost). Returns the card."""
    import os
    from stage_planner.learning.checkpoint import CARD_KEYS, file_sha256, load_checkpoint, save_policy
    actor, card = load_checkpoint(src, topo)
    actor.load_state_dict(res['state_dict'])
    pg = {'checkpoint': os.path.basename(src), 'git_commit': card.get('git_commit'),
          'wall_time_s': card.get('wall_time_s'), 'machine': card.get('machine')}
    return save_policy(path, actor, topo, cfg, structure_blind=cfg.structure_blind,
                       wall_time_s=(card.get('wall_time_s') or 0.0) + res['wall_s'], eval_result=eval_result,
                       curve=card.get('curve'),
                       extra={**{k: v for k, v in card.items() if k not in CARD_KEYS}, 'policy_gradient': pg,
                              'distill': card_block(cfg, res, file_sha256(src))})
