"""Re-evaluate committed policies with the one evaluator and store, in each model card, the
``stage-eval`` command that reproduces the card's number exactly.

    python scripts/recard_policies.py [FILE.pt ...]          # default: every policies/*/*.pt
    python scripts/recard_policies.py --check [FILE.pt ...]  # run each card's command, compare exactly
    python scripts/recard_policies.py --table                # results/policy_cards.md from the cards
    python scripts/recard_policies.py --command-only FILE.pt # benchmark cards: add the command, keep the number

Evaluation per card: benchmark policies (``trained_by: scripts/run_benchmarks.py``) keep the
benchmark's shared episode list (seed 7, batch 50, 1,000 episodes); every other policy gets
10,000 episodes with seed ``20000 + training seed`` and batch 1,000 (``TrainConfig.final_eval_seed``).
"""
from __future__ import annotations

import argparse
import contextlib
import glob
import io
import json
import os
import shlex
import sys

from topo_map.loader import load_map, overrides_from_args

from stage_planner.cli import eval as eval_cli
from stage_planner.core.evaluate import eval_command, eval_record, evaluate
from stage_planner.learning.checkpoint import card_path, read_card
from stage_planner.registry import resolve

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = {'seed': 7, 'batch': 50, 'episodes': 1000}


def map_argv(card: dict) -> list:
    """``--map`` plus the overrides that rebuild the map the card was trained on."""
    tc = card.get('train_config') or {}
    name = tc.get('map') or card['map']['name']
    base = load_map(name)
    argv = ['--map', name]
    if tc.get('passable_prob') is not None:
        argv += ['--passable-prob', str(tc['passable_prob'])]
    bench = card.get('trained_by') == 'scripts/run_benchmarks.py'   # its cards name N and T always
    n = card['map']['num_robots']
    if bench or n != len(base.scenario.robots):
        argv += ['--num-robots', str(n)]
    T = card['architecture']['actor']['horizon']
    if bench or T != base.scenario.horizon:
        argv += ['--horizon', str(T)]
    return argv


def plan(card: dict) -> dict:
    if card.get('trained_by') == 'scripts/run_benchmarks.py':
        return dict(BENCH)
    return {'seed': 20_000 + int(card.get('seed') or 0), 'batch': 1000, 'episodes': 10_000}


def recard(pt: str) -> dict:
    card = read_card(pt)
    argv = map_argv(card)
    args = eval_cli.build_parser().parse_args(argv + ['--policy', pt])
    topo = load_map(args.map, overrides_from_args(args))
    p = plan(card)
    r = evaluate(topo, resolve(pt, topo), p['episodes'], p['seed'], p['batch'])
    rel = os.path.relpath(os.path.abspath(pt), REPO)
    old = (card.get('eval') or {}).get('mean_capture_time')
    exact = (card.get('eval') or {}).get('exact_optimum')
    card['eval'] = eval_record(r, argv, ['--policy', rel], p['seed'], p['batch'])
    card['eval']['exact_optimum'] = exact
    with open(card_path(pt), 'w') as f:
        json.dump(card, f, indent=1, default=float)
    return {'policy': rel, 'old': old, 'new': r.mean_capture_time, 'command': card['eval']['command']}


def add_command(pt: str) -> dict:
    """A benchmark card's number already comes from this evaluator (the benchmark's shared episode
    list, seed 7, batch 50): store the command that reproduces it without evaluating again."""
    card = read_card(pt)
    ev = card.get('eval') or {}
    if card.get('trained_by') != 'scripts/run_benchmarks.py' or ev.get('seed') != BENCH['seed']:
        raise SystemExit(f'{pt}: --command-only is for benchmark cards (seed {BENCH["seed"]}) only')
    rel = os.path.relpath(os.path.abspath(pt), REPO)
    ev.update(batch=BENCH['batch'], evaluator='stage_planner.core.evaluate.evaluate',
              command=eval_command(map_argv(card), ['--policy', rel], ev['episodes'], ev['seed'], BENCH['batch']))
    card['eval'] = ev
    with open(card_path(pt), 'w') as f:
        json.dump(card, f, indent=1, default=float)
    return {'policy': rel, 'old': ev['mean_capture_time'], 'new': ev['mean_capture_time'], 'command': ev['command']}


def check(pt: str) -> str:
    """'' when the card's command reproduces its mean exactly, else what differs."""
    card = read_card(pt)
    cmd = (card.get('eval') or {}).get('command')
    if not cmd:
        return f'{pt}: model card has no eval.command'
    argv = shlex.split(cmd)[1:] + ['--json']
    buf = io.StringIO()
    with contextlib.chdir(REPO), contextlib.redirect_stdout(buf):
        rc = eval_cli.main(argv)
    if rc != 0:
        return f'{pt}: {cmd} exited {rc}'
    got = json.loads(buf.getvalue())['mean_capture_time']
    want = card['eval']['mean_capture_time']
    return '' if got == want else f'{pt}: card says {want}, {cmd} gives {got}'


def write_table(pts, path: str) -> None:
    """``path``: every card's evaluation and the command that reproduces it (read from the cards)."""
    lines = ['# Committed policies: their model-card evaluations', '',
             'Written by `python scripts/recard_policies.py --table` from the model cards; each number is '
             'reproduced exactly by the `stage-eval` command beside it (checked by '
             '`python scripts/recard_policies.py --check`, and for two cards by tests/test_model_cards.py).', '',
             '| policy | mean capture time | ci95 | episodes | exact optimum | reproduce |',
             '| --- | --- | --- | --- | --- | --- |']
    for pt in pts:
        ev = read_card(pt).get('eval') or {}
        if 'command' not in ev:
            continue
        opt = ev.get('exact_optimum')
        lines.append(f'| {os.path.relpath(pt, REPO)} | {ev["mean_capture_time"]:.3f} | {ev["ci95"]:.3f} | '
                     f'{ev["episodes"]} | {"" if opt is None else f"{opt:.3f}"} | `{ev["command"]}` |')
    with open(path, 'w') as f:
        f.write('\n'.join(lines) + '\n')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('policies', nargs='*', help='checkpoints (default: every policies/*/*.pt)')
    ap.add_argument('--check', action='store_true', help='only run each card\'s command and compare')
    ap.add_argument('--table', action='store_true', help='only write results/policy_cards.md from the cards')
    ap.add_argument('--command-only', action='store_true', help='benchmark cards: add the command, keep the number')
    a = ap.parse_args(argv)
    pts = a.policies or sorted(glob.glob(os.path.join(REPO, 'policies', '*', '*.pt')))
    if a.table:
        write_table(pts, os.path.join(REPO, 'results', 'policy_cards.md'))
        return 0
    bad = 0
    for pt in pts:
        if a.check:
            msg = check(pt)
            bad += bool(msg)
            print(msg or f'{pt}: ok', flush=True)
        else:
            row = add_command(pt) if a.command_only else recard(pt)
            print(f'{row["policy"]}: {row["old"]} -> {row["new"]:.4f}   {row["command"]}', flush=True)
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
