"""``stage-train``: train a STAGE actor on a map and write ``FILE.pt`` + model card + learning curve.

    stage-train --map MAP [--passable-prob P] [--num-robots N] [--horizon T] [--config FILE.yaml]
                [--seed S] [--updates K] [--max-minutes M] --out FILE.pt

Without ``--config`` the recommended recipe ``config/train_default.yaml`` is used (the
:class:`~stage_planner.learning.train_config.TrainConfig` defaults are the paper's method alone):
the policy gradient, then ``distill_rounds`` rounds of lookahead distillation on the kept actor
(:mod:`stage_planner.learning.distill`; ``--distill-rounds 0`` skips it). The model card's
``eval.command`` is the ``stage-eval`` command that reproduces its ``eval.mean_capture_time`` exactly.
"""
from __future__ import annotations

import argparse
import csv
import os
import sys
from dataclasses import fields
from typing import List, Optional

from topo_map.loader import MapError, ScenarioOverrides, add_override_args, load_map

from stage_planner.cli.common import OneLineParser, fail
from stage_planner.core.resources import package_config
from stage_planner.core.evaluate import DEFAULT_BATCH, eval_record, evaluate
from stage_planner.learning.train_config import ConfigError, TrainConfig, field_help
from stage_planner.planners.exact import ExactError, ExactPlanner

DEFAULT_CONFIG = 'train_default.yaml'
EXACT_MAX_NODES = 40   # the exact DP is tried on small maps only (minutes on OFFICE/MUSEUM)


def build_parser() -> OneLineParser:
    ap = OneLineParser(prog='stage-train', description='Train a STAGE actor (and critic) on a map.')
    ap.add_argument('--map', help='shipped map name or YAML path (default: the config\'s, simple_case)')
    ap.add_argument('--config', default=None, metavar='FILE.yaml',
                    help='TrainConfig fields (default: the recommended recipe, config/train_default.yaml)')
    ap.add_argument('--seed', type=int, default=None, help='seeds torch, the env and the evaluations')
    ap.add_argument('--ablation', default=None, help='none | no_bi_scale | no_long_range | no_counterfactual | '
                                                     'no_entropy | structure_blind')
    ap.add_argument('--updates', type=int, default=None, help='update rounds (one rollout batch each)')
    ap.add_argument('--max-minutes', type=float, default=None, help='wall-time budget; the best checkpoint is kept')
    ap.add_argument('--final-eval-episodes', type=int, default=None, help='episodes of the model card evaluation')
    ap.add_argument('--no-progress', action='store_true', help='no progress bar (log lines instead)')
    ap.add_argument('--out', required=True, metavar='FILE.pt', help='checkpoint to write (+ .json, .curve.*)')
    add_override_args(ap)
    add_field_args(ap)
    return ap


# fields with a flag of their own above (map / scenario overrides / budget)
_OWN_FLAGS = {'map', 'passable_prob', 'num_robots', 'horizon', 'seed', 'ablation', 'updates', 'max_minutes',
              'final_eval_episodes'}


def _none_or(conv):
    def parse(text: str):
        return None if text.lower() in ('none', 'null') else conv(text)
    parse.__name__ = conv.__name__
    return parse


def add_field_args(ap, only: Optional[tuple] = None) -> None:
    """One flag per remaining TrainConfig field (``--lr-actor``, ``--team-distance`` /
    ``--no-team-distance``, ``--imitation none``, ...; with ``only``, those fields alone), help text =
    the field's doc; a flag not given is absent from the namespace (``SUPPRESS``), so it leaves the
    config's value."""
    docs = field_help()
    g = ap.add_argument_group('TrainConfig fields (each overrides --config; defaults: the recipe YAML, else the '
                              'dataclass value shown)')
    for f in fields(TrainConfig):
        if f.name in _OWN_FLAGS or (only is not None and f.name not in only):
            continue
        d = f.default
        kw = dict(default=argparse.SUPPRESS, dest=f'field_{f.name}', help=f'{docs.get(f.name, "")} [dataclass: {d!r}]')
        if isinstance(d, bool):
            g.add_argument('--' + f.name.replace('_', '-'), action=argparse.BooleanOptionalAction, **kw)
        else:
            conv = type(d) if d is not None else str
            g.add_argument('--' + f.name.replace('_', '-'), type=_none_or(conv) if f.type.startswith('Optional') else conv,
                           metavar=conv.__name__.upper(), **kw)


def config_from_args(args) -> TrainConfig:
    cfg = TrainConfig.from_yaml(args.config or package_config(DEFAULT_CONFIG))
    if args.ablation is not None:
        cfg = TrainConfig.from_dict({'ablation': args.ablation}, cfg)
    cfg = cfg.apply_ablation() if cfg.ablation != 'none' else cfg
    over = {'map': args.map, 'passable_prob': args.passable_prob, 'num_robots': args.num_robots,
            'horizon': args.horizon, 'seed': args.seed, 'updates': args.updates,
            'max_minutes': args.max_minutes, 'final_eval_episodes': args.final_eval_episodes}
    over = {k: v for k, v in over.items() if v is not None}
    for name, v in vars(args).items():     # only the flags given (the others are suppressed)
        if name.startswith('field_'):
            over[name[len('field_'):]] = v
    return TrainConfig.from_dict(over, cfg, source='command line').validate()


def exact_optimum(topo) -> Optional[float]:
    """Exact optimal mean capture time, or None where the exact planner refuses the map."""
    if topo.num_nodes > EXACT_MAX_NODES:
        return None
    try:
        return float(ExactPlanner(topo).optimal_mean_capture_time())
    except ExactError:
        return None


def final_eval(cfg: TrainConfig, topo, policy, out: str) -> dict:
    """The model card's evaluation, with the ``stage-eval`` command that reproduces it."""
    seed, batch = cfg.final_eval_seed(), min(DEFAULT_BATCH, cfg.final_eval_episodes)
    r = evaluate(topo, policy, episodes=cfg.final_eval_episodes, seed=seed, batch=batch)
    return eval_record(r, cfg.map_argv(), ['--policy', out], seed, batch)


def write_curve(curve: List[dict], base: str, title: str, optimum: Optional[float] = None) -> None:
    """``base.curve.csv`` and ``base.curve.png``: greedy mean capture time against training episodes."""
    with open(base + '.curve.csv', 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=['update', 'episodes', 'mean_capture_time', 'ci95', 'wall_s'])
        w.writeheader()
        for row in curve:
            w.writerow({k: (f'{v:.4f}' if isinstance(v, float) else v) for k, v in row.items()})
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([r['episodes'] for r in curve], [r['mean_capture_time'] for r in curve], marker='.',
            label='greedy policy')
    if optimum is not None:
        ax.axhline(optimum, color='k', ls='--', lw=1, label=f'exact optimum {optimum:.3f}')
    ax.set_xlabel('training episodes')
    ax.set_ylabel('mean capture time')
    ax.set_title(title, fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(base + '.curve.png', dpi=100)
    plt.close(fig)


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        if not args.out.endswith('.pt'):
            raise ConfigError(f'--out must end in .pt, got {args.out!r}')
        out_dir = os.path.dirname(os.path.abspath(args.out))
        if not os.path.isdir(out_dir):
            raise ConfigError(f'--out: directory {out_dir} does not exist')
        topo = load_map(cfg.map, ScenarioOverrides(cfg.passable_prob, cfg.num_robots, cfg.horizon))
    except (ConfigError, MapError, ValueError) as e:
        return fail('stage-train', str(e))
    # torch only from here on: a bad flag or map is refused without it
    from stage_planner.learning.checkpoint import save_policy
    from stage_planner.learning.train import card_extra, train
    print('stage-train config: ' + ', '.join(f'{k}={v}' for k, v in cfg.to_dict().items()), file=sys.stderr)
    print(f'stage-train derived: total_episodes={cfg.total_episodes()}, beta {cfg.beta(0):.4g} -> '
          f'{cfg.beta(cfg.updates):.4g}', file=sys.stderr)
    from stage_planner.learning.parallel import WorkerError
    try:
        res = train(cfg, topo, progress=not args.no_progress, log=lambda s: print(s, file=sys.stderr))
    except WorkerError as e:          # --workers > 1: another training process died (its traceback is above)
        return fail('stage-train', str(e), code=1)
    tr = res['trainer']
    extra, wall = {**card_extra(res), 'best_periodic_eval': res['best_eval'].to_dict()}, res['wall_time']
    if cfg.distill_rounds > 0:        # the recipe's last stage, on the kept actor
        from stage_planner.learning.distill import card_block, distill
        dres = distill(cfg, topo, tr.actor, log=lambda s: print(s, file=sys.stderr))
        tr.actor.load_state_dict(dres['state_dict'])
        extra['distill'], wall = card_block(cfg, dres), wall + dres['wall_s']
    fe = final_eval(cfg, topo, tr.policy(), args.out)
    opt = exact_optimum(topo)
    fe['exact_optimum'] = opt
    save_policy(args.out, tr.actor, topo, cfg, structure_blind=cfg.structure_blind,
                wall_time_s=wall, eval_result=fe, curve=res['curve'], extra=extra)
    title = f'{topo.name} p={cfg.passable_prob} ablation={cfg.ablation} seed={cfg.seed}'
    write_curve(res['curve'], args.out[:-3], title, opt)
    print(f'stage-train: wrote {args.out} (+ .json, .curve.csv, .curve.png); greedy mean capture time '
          f'{fe["mean_capture_time"]:.3f} +- {fe["ci95"]:.3f} over {fe["episodes"]} episodes'
          + (f', exact optimum {opt:.3f}' if opt is not None else '') + f', wall {wall:.0f} s',
          file=sys.stderr)
    print(f'stage-train: reproduce with: {fe["command"]}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
