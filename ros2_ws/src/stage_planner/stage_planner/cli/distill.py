"""``stage-distill``: the recipe's last stage on a checkpoint trained without it.

    stage-distill --policy IN.pt --out OUT.pt [--map MAP] [--passable-prob P] [--num-robots N]
                  [--horizon T] [--config FILE.yaml] [--distill-rounds R ...] [--final-eval-episodes K]

Distils the rollout lookahead over ``IN.pt`` back into it (:mod:`stage_planner.learning.distill`) and
writes ``OUT.pt`` with a model card: ``IN``'s training record, the ``distill`` entry (settings, each
round's validation score, the round kept, ``IN``'s SHA-256) and a final evaluation whose
``stage-eval`` command reproduces it. The result is the one ``stage-train`` with the same
distillation settings would have written (the same actor; the test suite checks it). The map and
its overrides default to those ``IN`` was trained with (its card); the distillation settings to the
recommended recipe's (``config/train_default.yaml``, or ``--config``), each one a flag.
"""
from __future__ import annotations

import os
import sys
from dataclasses import fields
from typing import List, Optional

from topo_map.loader import MapError, ScenarioOverrides, add_override_args, load_map

from stage_planner.cli.common import OneLineParser, fail
from stage_planner.cli.train import DEFAULT_CONFIG, add_field_args, exact_optimum, final_eval
from stage_planner.core.resources import package_config
from stage_planner.learning.train_config import ConfigError, TrainConfig

DISTILL_ONLY = tuple(f.name for f in fields(TrainConfig) if f.name.startswith('distill_'))


def build_parser() -> OneLineParser:
    ap = OneLineParser(prog='stage-distill', description='Distil the rollout lookahead over a trained STAGE actor '
                                                         'back into it (the recipe\'s last stage).')
    ap.add_argument('--policy', required=True, metavar='IN.pt', help='trained checkpoint (with its model card)')
    ap.add_argument('--out', required=True, metavar='OUT.pt', help='distilled checkpoint to write (+ .json)')
    ap.add_argument('--map', help="map name or YAML path (default: the one IN.pt's card names)")
    ap.add_argument('--config', default=None, metavar='FILE.yaml',
                    help='distillation settings (distill_* fields; default: the recommended recipe)')
    ap.add_argument('--final-eval-episodes', type=int, default=None,
                    help="episodes of the model card's evaluation (default: IN.pt's training config)")
    add_override_args(ap)
    add_field_args(ap, only=DISTILL_ONLY)
    return ap


def config_from(args, card: dict) -> TrainConfig:
    """IN's training config with the distillation settings (recipe < --config < flags) and the map
    and overrides of the command line where given."""
    trained = TrainConfig.from_card(card, source=f'{args.policy} model card')
    settings = TrainConfig.from_yaml(args.config or package_config(DEFAULT_CONFIG))
    over = {k: getattr(settings, k) for k in DISTILL_ONLY}
    over.update({k: v for k, v in (('map', args.map), ('passable_prob', args.passable_prob),
                                   ('num_robots', args.num_robots), ('horizon', args.horizon),
                                   ('final_eval_episodes', args.final_eval_episodes)) if v is not None})
    over.update({name[len('field_'):]: v for name, v in vars(args).items() if name.startswith('field_')})
    cfg = TrainConfig.from_dict(over, trained, source='command line').validate()
    if cfg.distill_rounds < 1:
        raise ConfigError('config: distill_rounds must be >= 1 for stage-distill (0 would copy the checkpoint)')
    return cfg


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    # torch only once the paths are good: a bad flag is refused without it
    try:
        for flag, path in (('--policy', args.policy), ('--out', args.out)):
            if not path.endswith('.pt'):
                raise ConfigError(f'{flag} must end in .pt, got {path!r}')
        if not os.path.isfile(args.policy):
            raise ConfigError(f'--policy: {args.policy} does not exist')
        out_dir = os.path.dirname(os.path.abspath(args.out))
        if not os.path.isdir(out_dir):
            raise ConfigError(f'--out: directory {out_dir} does not exist')
        if os.path.abspath(args.out) == os.path.abspath(args.policy):
            raise ConfigError('--out must not be --policy: the trained checkpoint is the teacher\'s base and is kept')
        from stage_planner.learning.checkpoint import CheckpointError, load_checkpoint, read_card
        try:
            card = read_card(args.policy)
            if 'distill' in card:
                raise ConfigError(f'{args.policy} is distilled already (its card has a distill entry): pass the '
                                  f'checkpoint it was distilled from')
            cfg = config_from(args, card)
            topo = load_map(cfg.map, ScenarioOverrides(cfg.passable_prob, cfg.num_robots, cfg.horizon))
            actor, _ = load_checkpoint(args.policy, topo)
        except CheckpointError as e:
            raise ConfigError(str(e)) from None
    except (ConfigError, MapError, ValueError) as e:
        return fail('stage-distill', str(e))
    from stage_planner.core.observation import MapStatic
    from stage_planner.learning.distill import distill, distill_settings, save_distilled
    from stage_planner.learning.learned_policy import LearnedPolicy
    print('stage-distill settings: ' + ', '.join(f'{k}={v}' for k, v in distill_settings(cfg).items()), file=sys.stderr)
    res = distill(cfg, topo, actor, log=lambda s: print(s, file=sys.stderr))
    actor.load_state_dict(res['state_dict'])
    fe = final_eval(cfg, topo, LearnedPolicy(actor, MapStatic.from_topo(topo), cfg.structure_blind), args.out)
    fe['exact_optimum'] = exact_optimum(topo)
    save_distilled(args.out, args.policy, cfg, topo, res, eval_result=fe)
    print(f'stage-distill: wrote {args.out} (+ .json); round {res["kept_round"]} kept of {cfg.distill_rounds} '
          f'(0: the checkpoint itself); greedy mean capture time {fe["mean_capture_time"]:.3f} +- {fe["ci95"]:.3f} '
          f'over {fe["episodes"]} episodes, wall {res["wall_s"]:.0f} s', file=sys.stderr)
    print(f'stage-distill: reproduce with: {fe["command"]}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
