#!/usr/bin/env python3
"""Team-size benchmark (default maps OFFICE and MUSEUM): STAGE, the structure-blind learned baseline, the two
shortest-path planners and the receding-horizon MILP planner (Fig. 5 style).

Per (map, team size N): STAGE and the structure-blind baseline are trained (``--seeds`` seeds each,
library ``stage_planner.learning.train.train``; policies + model cards under ``--policies/<map>/``);
when the recipe distils (``distill_rounds`` > 0, STAGE only) the policy-gradient checkpoint is kept as
``<method>_n<N>_s<seed>_pg.pt`` and its distillation (``stage_planner.learning.distill``, as in
``stage-train``) is the configuration's policy ``<method>_n<N>_s<seed>.pt``; then
every method is evaluated on the SAME episodes: batch j of ``--eval-batch`` episodes is reset with
``Scenario(seed=eval_seed * 1000 + j)`` (edge statuses, target start and target motion draws fixed
per batch, independent of the policy), so a method evaluated on fewer episodes (``--milp-episodes``,
``--learned-episodes``) sees a prefix of the same episode list.

``stage_lookahead`` (not run by default: ``--methods stage_lookahead``) is the rollout lookahead
(``stage_planner.planners.lookahead``, ``--lookahead-samples`` graphs per candidate move) over each
STAGE seed's policy-gradient checkpoint (the distillation's teacher), evaluated on the first
``--lookahead-episodes`` episodes of the same list; it runs after every other configuration, and is
run again when that checkpoint changes.

Resumable: each configuration writes ``<out>/raw/<map>_n<N>_<method>[_s<seed>].json`` and is skipped
when that file exists (a trained ``.pt`` with its card is reused). At the end (and with
``--report-only``) the raw files are aggregated into ``<out>/benchmarks.{md,csv,png}``.

    nice -n 10 python scripts/run_benchmarks.py [--maps office museum] [--team-sizes 2 3 4 5]
        [--seeds 3] [--episodes 1000] [--milp-episodes K] [--learned-episodes K]
        [--train-updates U] [--train-minutes M] [--jobs J] [--ray ADDRESS] [--out results] [--smoke]

Where the configurations run: ``--jobs 1`` in this process, ``--jobs J`` in a local process pool,
``--ray local`` as Ray tasks on a Ray instance started here (``--jobs`` CPUs), ``--ray ADDRESS``
(e.g. ``ray://head:10001`` or ``auto``) on an existing Ray cluster whose workers have this
repository installed (``scripts/bootstrap.sh``); one task per configuration, one CPU each, and the
raw files are written by the tasks, so an interrupted cluster run resumes like a local one.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import json
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from stage_planner.core.machine import die_with_parent, invocation, machine_info as machine

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG_DIR = os.path.join(REPO, 'ros2_ws', 'src', 'stage_planner', 'config')
RECIPE_YAML = os.path.join(CONFIG_DIR, 'train_default.yaml')
SHORT_YAML = os.path.join(CONFIG_DIR, 'bench_train.yaml')     # --smoke: no MILP demonstrations
PLANNERS = ('optimistic', 'conservative')
LEARNED = ('stage', 'structure_blind')
METHODS = LEARNED + PLANNERS + ('milp',)
DERIVED = ('stage_lookahead',)     # over a trained STAGE policy; outside the full grid, run on request
LABEL = {'stage': 'STAGE', 'structure_blind': 'structure-blind (CE-PG-like)', 'optimistic': 'optimistic SP',
         'conservative': 'conservative SP', 'milp': 'MILP (MESPP, receding horizon)',
         'stage_lookahead': 'STAGE + lookahead'}
FULL = {'maps': ['office', 'museum'], 'team_sizes': [2, 3, 4, 5], 'seeds': 3, 'episodes': 1000}


# --------------------------------------------------------------------------- configuration
@dataclass
class BenchConfig:
    """Everything one benchmark run depends on (logged at start and written into the report)."""

    maps: List[str] = field(default_factory=lambda: ['office', 'museum'])  # shipped map names or paths
    team_sizes: List[int] = field(default_factory=lambda: [2, 3, 4, 5])      # N values (ScenarioOverrides)
    seeds: int = 3                  # training seeds per learned method and configuration (0..seeds-1)
    episodes: int = 1000            # evaluation episodes per method (planners)
    milp_episodes: Optional[int] = None     # MILP episodes (prefix of the same list); None = episodes
    learned_episodes: Optional[int] = None  # STAGE / blind episodes per seed; None = episodes
    lookahead_episodes: Optional[int] = None  # STAGE + lookahead episodes per seed; None = episodes
    lookahead_samples: int = 16     # RolloutLookahead samples: graphs per candidate move (16: every outcome of 4 edges)
    eval_seed: int = 7              # fixed evaluation seed (batch j is reset with seed eval_seed*1000+j)
    eval_batch: int = 50            # episodes per evaluation batch (the unit of the shared episode list)
    horizon: int = 30               # T (uncaptured counts T)
    train_config: str = RECIPE_YAML  # TrainConfig YAML for both learned methods (default: the recommended recipe)
    train_updates: Optional[int] = None   # override TrainConfig.updates
    train_minutes: Optional[float] = None  # override TrainConfig.max_minutes
    train_batch: Optional[int] = None     # override TrainConfig.batch_episodes
    milp_horizon: int = 8           # MilpConfig.horizon
    milp_time_limit: float = 1.0    # MilpConfig.time_limit, seconds per solve
    milp_gap: float = 0.1           # MilpConfig.mip_gap (absolute, expected capture steps)
    methods: List[str] = field(default_factory=lambda: list(METHODS))  # subset to run
    jobs: int = os.cpu_count() or 1  # parallel worker processes (with ray local: the instance's CPUs)
    ray: Optional[str] = None       # None: this machine; 'local': a Ray instance started here; else a Ray address
    out: str = os.path.join(REPO, 'results')     # benchmarks.{md,csv,png} + raw/
    policies: str = os.path.join(REPO, 'policies')  # <policies>/<map>/<method>_n<N>_s<seed>.pt
    smoke: bool = False             # tiny run for tests

    def k(self, method: str) -> int:
        if method == 'milp' and self.milp_episodes:
            return min(self.milp_episodes, self.episodes)
        if method in LEARNED and self.learned_episodes:
            return min(self.learned_episodes, self.episodes)
        if method in DERIVED and self.lookahead_episodes:
            return min(self.lookahead_episodes, self.episodes)
        return self.episodes


class UsageError(Exception):
    """A bad flag value (one line)."""


def parse_args(argv=None) -> BenchConfig:
    ap = argparse.ArgumentParser(prog='run_benchmarks.py', description=__doc__.split('\n')[0])
    ap.add_argument('--maps', nargs='+')
    ap.add_argument('--team-sizes', nargs='+', type=int)
    ap.add_argument('--seeds', type=int)
    ap.add_argument('--episodes', type=int)
    ap.add_argument('--milp-episodes', type=int)
    ap.add_argument('--learned-episodes', type=int)
    ap.add_argument('--lookahead-episodes', type=int, help='stage_lookahead: episodes per seed (a prefix of the list)')
    ap.add_argument('--lookahead-samples', type=int, help='stage_lookahead: graphs per candidate move (default 16)')
    ap.add_argument('--eval-seed', type=int)
    ap.add_argument('--eval-batch', type=int)
    ap.add_argument('--train-config', metavar='FILE.yaml')
    ap.add_argument('--train-updates', type=int)
    ap.add_argument('--train-minutes', type=float)
    ap.add_argument('--train-batch', type=int)
    ap.add_argument('--milp-horizon', type=int)
    ap.add_argument('--milp-time-limit', type=float)
    ap.add_argument('--methods', nargs='+')
    ap.add_argument('--jobs', type=int, help='configurations run at once on this machine (default: the cores)')
    ap.add_argument('--ray', metavar='ADDRESS', help="run the configurations as Ray tasks: 'local' (a Ray instance "
                    "started here) or a cluster address such as ray://head:10001 or auto")
    ap.add_argument('--out')
    ap.add_argument('--policies')
    ap.add_argument('--smoke', action='store_true', help='tiny run: simple_case, N=2, 1 seed, 2 updates, 50 episodes')
    ap.add_argument('--report-only', action='store_true', help='only aggregate existing raw results')
    ap.error = lambda msg: (_ for _ in ()).throw(UsageError(msg))   # one line, no usage dump
    a = ap.parse_args(argv)
    cfg = BenchConfig()
    if a.smoke:
        cfg = dataclasses.replace(cfg, maps=['simple_case'], team_sizes=[2], seeds=1, episodes=50,
                                  milp_episodes=10, train_updates=2, train_batch=8, eval_batch=25,
                                  horizon=20, milp_horizon=3, jobs=1, smoke=True, train_config=SHORT_YAML)
    for k in ('maps', 'team_sizes', 'seeds', 'episodes', 'milp_episodes', 'learned_episodes', 'lookahead_episodes',
              'lookahead_samples', 'eval_seed',
              'eval_batch', 'train_config', 'train_updates', 'train_minutes', 'train_batch', 'milp_horizon',
              'milp_time_limit', 'methods', 'jobs', 'ray', 'out', 'policies'):
        v = getattr(a, k)
        if v is not None:
            cfg = dataclasses.replace(cfg, **{k: v})
    check(cfg)
    return cfg, a.report_only


def check(cfg: BenchConfig) -> None:
    from topo_map.loader import MapError, load_map
    for m in cfg.methods:
        if m not in METHODS + DERIVED:
            raise UsageError(f'--methods: unknown method {m!r} (choose from {", ".join(METHODS + DERIVED)})')
    for name, v, lo in (('--seeds', cfg.seeds, 1), ('--episodes', cfg.episodes, 1), ('--jobs', cfg.jobs, 1),
                        ('--eval-batch', cfg.eval_batch, 1), ('--milp-horizon', cfg.milp_horizon, 1),
                        ('--milp-episodes', 1 if cfg.milp_episodes is None else cfg.milp_episodes, 1),
                        ('--learned-episodes', 1 if cfg.learned_episodes is None else cfg.learned_episodes, 1),
                        ('--lookahead-episodes', 1 if cfg.lookahead_episodes is None else cfg.lookahead_episodes, 1),
                        ('--lookahead-samples', cfg.lookahead_samples, 1),
                        ('--train-updates', 1 if cfg.train_updates is None else cfg.train_updates, 1)):
        if v < lo:
            raise UsageError(f'{name} must be >= {lo}, got {v}')
    if any(n < 1 for n in cfg.team_sizes):
        raise UsageError(f'--team-sizes must all be >= 1, got {cfg.team_sizes}')
    if cfg.train_minutes is not None and cfg.train_minutes <= 0:
        raise UsageError(f'--train-minutes must be > 0, got {cfg.train_minutes}')
    if cfg.milp_time_limit < 0:
        raise UsageError(f'--milp-time-limit must be >= 0, got {cfg.milp_time_limit}')
    if cfg.ray is not None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise UsageError('--ray needs the ray package (pip install ray; it is in requirements.txt)') from None
    if any(m in LEARNED + DERIVED for m in cfg.methods) and not os.path.isfile(cfg.train_config):
        raise UsageError(f'--train-config: no such file {cfg.train_config}')
    for m in cfg.maps:
        try:
            load_map(m)
        except MapError as e:
            raise UsageError(f'--maps: {e}')


# --------------------------------------------------------------------------- evaluation
def topo_for(map_name: str, N: int, horizon: int):
    from topo_map.loader import ScenarioOverrides, load_map
    return load_map(map_name, ScenarioOverrides(num_robots=N, horizon=horizon))


def repo_path(path: str) -> str:
    """``path`` as the stored commands use it from the repository root: relative inside it, else absolute."""
    path = os.path.abspath(path)
    return os.path.relpath(path, REPO) if path.startswith(REPO + os.sep) else path


def map_arg(map_name: str) -> str:
    """The ``--map`` value that finds ``map_name`` again from the repository root: a shipped name as is."""
    return repo_path(map_name) if os.path.isfile(map_name) else map_name


def raw_path(cfg: BenchConfig, map_name: str, N: int, method: str, seed: Optional[int]) -> str:
    base = f'{os.path.splitext(os.path.basename(map_name))[0]}_n{N}_{method}'
    return os.path.join(cfg.out, 'benchmarks_raw', base + (f'_s{seed}' if seed is not None else '') + '.json')


def policy_path(cfg: BenchConfig, map_name: str, N: int, method: str, seed: int) -> str:
    m = os.path.splitext(os.path.basename(map_name))[0]
    return os.path.join(cfg.policies, m, f'{method}_n{N}_s{seed}.pt')


def learned_config(cfg: BenchConfig, map_name: str, method: str, seed: int):
    """The TrainConfig one learned configuration trains with (the YAML + this run's overrides)."""
    from stage_planner.learning.train_config import TrainConfig
    tc = TrainConfig.from_yaml(cfg.train_config)
    over = {'map': map_name, 'seed': seed}
    if cfg.train_updates is not None:
        over['updates'] = cfg.train_updates
        over['eval_every'] = max(1, min(tc.eval_every, cfg.train_updates))
    if cfg.train_minutes is not None:
        over['max_minutes'] = cfg.train_minutes
    if cfg.train_batch is not None:
        over['batch_episodes'] = cfg.train_batch
    if cfg.smoke:
        over['eval_episodes'] = 20
    if method == 'structure_blind':       # the baseline's own method: no lookahead distillation
        over.update(ablation='structure_blind', distill_rounds=0)
    tc = TrainConfig.from_dict(over, tc)
    return (tc.apply_ablation() if tc.ablation != 'none' else tc).validate()


def pg_path(path: str, tc) -> str:
    """Where a learned configuration's policy-gradient checkpoint lives: beside the final one
    (``<name>_pg.pt``) when the recipe distils it, else the final one itself."""
    return path[:-3] + '_pg.pt' if tc.distill_rounds > 0 else path


def distilled_from(path: str, src: str, tc) -> bool:
    """True when ``path`` holds the distillation of the checkpoint ``src`` with ``tc``'s settings
    (its card's ``distill`` block names ``src``'s SHA-256 and the settings)."""
    from stage_planner.learning.checkpoint import card_path, file_sha256, read_card
    from stage_planner.learning.distill import distill_settings
    if not (os.path.isfile(path) and os.path.isfile(card_path(path)) and os.path.isfile(src)):
        return False
    d = read_card(path).get('distill') or {}
    return (d.get('source_sha256') == file_sha256(src)
            and d.get('settings') == json.loads(json.dumps(distill_settings(tc))))


def final_current(path: str, tc) -> bool:
    """The final policy of a learned configuration is this recipe's: trained with ``tc`` and, when
    the recipe distils, the distillation of the policy-gradient checkpoint beside it."""
    return trained_with(path, tc) and (tc.distill_rounds == 0 or distilled_from(path, pg_path(path, tc), tc))


def move_pg_checkpoint(path: str, tc) -> None:
    """A policy-gradient checkpoint at the final path (a run before the recipe distilled, or with
    ``distill_rounds`` 0) moves to :func:`pg_path`, where it is reused and distilled, with its card
    naming the new file."""
    from stage_planner.learning.checkpoint import card_path, read_card
    src = pg_path(path, tc)
    if src == path or os.path.exists(src) or not os.path.isfile(card_path(path)) or 'distill' in read_card(path):
        return
    card = read_card(path)
    card['checkpoint'] = os.path.basename(src)
    if card.get('eval') and card['eval'].get('command'):
        card['eval']['command'] = card['eval']['command'].replace(f'--policy {repo_path(path)} ',
                                                                  f'--policy {repo_path(src)} ')
    with open(card_path(src), 'w') as f:
        json.dump(card, f, indent=1)
    os.replace(path, src)
    os.remove(card_path(path))


def trained_with(path: str, tc) -> bool:
    """True when the checkpoint at ``path`` exists with a model card whose training config is ``tc``
    (but for the distillation's settings): a policy trained with another recipe or budget is trained
    again, never reused."""
    from stage_planner.learning.checkpoint import card_path, read_card
    if not (os.path.isfile(path) and os.path.isfile(card_path(path))):
        return False
    return tc.trained_like(read_card(path).get('train_config') or {})


def is_current(cfg: BenchConfig, row: dict, map_name: str) -> bool:
    """A result of this run's recipe: a learned method's policy was trained with this run's training
    config (and distilled with its settings) and evaluated as it is on disk now; a lookahead result was
    computed over the policy-gradient checkpoint now on disk with this run's samples."""
    from stage_planner.learning.checkpoint import file_sha256
    method, N, seed = row['method'], row['team_size'], row['seed']
    if method in DERIVED:
        tc = learned_config(cfg, map_name, 'stage', seed)
        path = pg_path(policy_path(cfg, map_name, N, 'stage', seed), tc)
        return (trained_with(path, tc) and row.get('lookahead_samples') == cfg.lookahead_samples
                and row.get('policy_sha256') == file_sha256(path))
    if method not in LEARNED:
        return True
    path, tc = policy_path(cfg, map_name, N, method, seed), learned_config(cfg, map_name, method, seed)
    if not final_current(path, tc):
        return False
    # a row without the hash is from before the recipe distilled: it evaluated a policy-gradient checkpoint
    sha = row.get('policy_sha256')
    return sha == file_sha256(path) if sha is not None else tc.distill_rounds == 0


def is_done(cfg: BenchConfig, task: tuple) -> bool:
    """A configuration is done when its raw file exists and is current (:func:`is_current`):
    resuming after a recipe change re-trains, after a re-training re-runs the lookahead."""
    map_name, N, method, seed = task
    path = raw_path(cfg, *task)
    if not os.path.isfile(path):
        return False
    with open(path) as f:
        return is_current(cfg, json.load(f), map_name)


def train_learned(cfg: BenchConfig, topo, map_name: str, method: str, seed: int, path: str) -> dict:
    """Train one learned policy with the library trainer and save it with its model card."""
    import torch
    from stage_planner.learning.checkpoint import save_policy
    from stage_planner.learning.train import card_extra, train
    tc = learned_config(cfg, map_name, method, seed)
    torch.manual_seed(seed)
    res = train(tc, topo, progress=False, log=lambda s: None)
    tr = res['trainer']
    os.makedirs(os.path.dirname(path), exist_ok=True)
    save_policy(path, tr.actor, topo, tc, structure_blind=tc.structure_blind, wall_time_s=res['wall_time'],
                eval_result=None, curve=res['curve'],
                extra={**card_extra(res), 'trained_by': 'scripts/run_benchmarks.py',
                       'team_size': len(topo.scenario.robots)})
    return {'updates_run': res['updates_run'], 'episodes_trained': tr.episodes_done,
            'train_wall_s': res['wall_time']}


def run_task(cfg: BenchConfig, map_name: str, N: int, method: str, seed: Optional[int]) -> dict:
    """One configuration: (train,) evaluate, write its raw JSON. Runs in a worker process. A
    configuration that another run of the benchmark finished meanwhile (two runs sharing one output
    directory, e.g. one per map) is read, not run again."""
    if is_done(cfg, (map_name, N, method, seed)):
        with open(raw_path(cfg, map_name, N, method, seed)) as f:
            return dict(json.load(f), total_s=0.0)
    from stage_planner.core.machine import limit_threads
    limit_threads(1)
    t0 = time.time()
    topo = topo_for(map_name, N, cfg.horizon)
    extra: dict = {}
    if method in LEARNED:
        from stage_planner.learning.checkpoint import file_sha256, load_checkpoint, load_policy, read_card
        path, tc = policy_path(cfg, map_name, N, method, seed), learned_config(cfg, map_name, method, seed)
        move_pg_checkpoint(path, tc)
        src = pg_path(path, tc)
        if not trained_with(src, tc):
            extra.update(train_learned(cfg, topo, map_name, method, seed, src))
        else:
            card = read_card(src)
            extra.update({'updates_run': card.get('updates_run'), 'episodes_trained': card.get('episodes_trained'),
                          'train_wall_s': card.get('wall_time_s'), 'reused_checkpoint': True})
        if src != path and not distilled_from(path, src, tc):
            from stage_planner.learning.distill import distill, save_distilled
            save_distilled(path, src, tc, topo, distill(tc, topo, load_checkpoint(src, topo)[0]))
        if src != path:
            d = read_card(path)['distill']
            extra.update(distill_wall_s=d['wall_s'], distill_kept_round=d['kept_round'])
        policy = load_policy(path, topo)
        extra.update(policy=repo_path(path), policy_sha256=file_sha256(path))
    elif method in DERIVED:
        from stage_planner.learning.checkpoint import file_sha256, load_policy
        from stage_planner.planners.lookahead import LookaheadPolicy
        tc = learned_config(cfg, map_name, 'stage', seed)
        path = pg_path(policy_path(cfg, map_name, N, 'stage', seed), tc)
        if not trained_with(path, tc):
            raise RuntimeError(f'{method}: no STAGE policy-gradient checkpoint trained with this recipe at {path}')
        policy = LookaheadPolicy(topo, load_policy(path, topo), cfg.lookahead_samples)
        extra.update({'policy': repo_path(path), 'policy_sha256': file_sha256(path),
                      'lookahead_samples': cfg.lookahead_samples})
    elif method == 'milp':
        from stage_planner.planners.milp_planner import MilpConfig, MilpPlanner
        policy = MilpPlanner(topo, MilpConfig(horizon=cfg.milp_horizon, time_limit=cfg.milp_time_limit,
                                              mip_gap=cfg.milp_gap))
    else:
        from stage_planner.planners.baselines import BASELINES
        policy = BASELINES[method]()
    t1 = time.time()
    from stage_planner.core.evaluate import evaluate
    res = evaluate(topo, policy, cfg.k(method), cfg.eval_seed, cfg.eval_batch)
    r = {'capture_times': res.capture_times, 'captured': res.captured}
    if method == 'milp':
        s = policy.stats
        extra['milp'] = {'solves': s.solves, 'cache_hits': s.cache_hits, 'fallbacks': s.fallbacks,
                         'time_limited': s.time_limited,
                         'mean_solve_s': s.seconds / max(s.solves, 1), 'config': dataclasses.asdict(policy.config)}
    ct = r['capture_times']
    # the report reads the map from these rows, never by name: a map outside the package has none
    out = {'map': topo.name, 'map_arg': map_arg(map_name), 'num_nodes': topo.num_nodes,
           'prior_nodes': len(topo.scenario.target_prior), 'team_size': N, 'method': method, 'seed': seed, 'episodes': int(len(ct)),
           'eval_seed': cfg.eval_seed, 'eval_batch': cfg.eval_batch, 'horizon': cfg.horizon,
           'mean_capture_time': float(ct.mean()), 'capture_rate': float(r['captured'].mean()),
           'capture_times': ct.tolist(), 'eval_s': time.time() - t1, 'total_s': time.time() - t0, **extra}
    p = raw_path(cfg, map_name, N, method, seed)
    os.makedirs(os.path.dirname(p), exist_ok=True)
    with open(p + '.tmp', 'w') as f:
        json.dump(out, f)
    os.replace(p + '.tmp', p)        # atomic: a killed run never leaves a half file that counts as done
    return out


def tasks_for(cfg: BenchConfig) -> List[tuple]:
    out = []
    # cheap methods first so a partial run already has a full planner table
    # (the lookahead last: it needs the STAGE policies, and run_all runs it after the rest)
    order = [m for m in ('optimistic', 'conservative', 'milp', 'stage', 'structure_blind', 'stage_lookahead')
             if m in cfg.methods]
    for method in order:
        # seed-major for the learned methods: a partial run already has one seed of every configuration
        for seed in (range(cfg.seeds) if method in LEARNED + DERIVED else [None]):
            for map_name in cfg.maps:
                for N in cfg.team_sizes:
                    out.append((map_name, N, method, seed))
    return out


# --------------------------------------------------------------------------- report


def load_raw(cfg: BenchConfig, stale: Optional[List[str]] = None) -> List[dict]:
    """The raw results of this benchmark. A learned result whose policy was trained with another
    training config than this run's is left out (its file name is appended to ``stale``): one table
    never mixes recipes."""
    d = os.path.join(cfg.out, 'benchmarks_raw')
    rows = []
    if os.path.isdir(d):
        for fn in sorted(os.listdir(d)):
            if fn.endswith('.json'):
                with open(os.path.join(d, fn)) as f:
                    r = json.load(f)
                if not is_current(cfg, r, r.get('map_arg', r['map'])):
                    if stale is not None:
                        stale.append(fn)
                    continue
                rows.append(r)
    return rows


def aggregate(rows: List[dict]) -> List[dict]:
    """Pool episodes over seeds per (map, team size, method): mean, 95% CI (normal approx.; the seeds
    share the episode list, so the CI counts each episode once and adds the seeds' spread,
    :func:`stage_planner.core.stats.runs_ci95`)."""
    from stage_planner.core.stats import runs_ci95
    groups: Dict[tuple, List[dict]] = {}
    for r in rows:
        groups.setdefault((r['map'], r['team_size'], r['method']), []).append(r)
    out = []
    for (m, N, method), rs in sorted(groups.items()):
        mean, half = runs_ci95([r['capture_times'] for r in rs])
        seeds = sorted(r['seed'] for r in rs if r['seed'] is not None)
        out.append({'map': m, 'team_size': N, 'method': method, 'mean_capture_time': mean, 'ci95': half,
                    'capture_rate': float(np.mean([r['capture_rate'] for r in rs])),
                    'episodes_per_seed': rs[0]['episodes'], 'seeds': len(seeds) if seeds else '',
                    'seed_means': ' '.join(f'{r["mean_capture_time"]:.3f}' for r in sorted(rs, key=lambda r: r['seed'] or 0)) if seeds else '',
                    'updates_run': ' '.join(str(r.get('updates_run')) for r in rs) if seeds else '',
                    'seconds': sum(r['total_s'] for r in rs),
                    'milp_mean_solve_s': rs[0].get('milp', {}).get('mean_solve_s', ''),
                    'milp_fallbacks': rs[0].get('milp', {}).get('fallbacks', '')})
    return out


def write_csv(agg: List[dict], path: str) -> None:
    import csv
    keys = ['map', 'team_size', 'method', 'mean_capture_time', 'ci95', 'capture_rate', 'episodes_per_seed',
            'seeds', 'seed_means', 'updates_run', 'seconds', 'milp_mean_solve_s', 'milp_fallbacks']
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in agg:
            w.writerow({k: (f'{r[k]:.4f}' if isinstance(r[k], float) else r[k]) for k in keys})


def write_png(agg: List[dict], path: str, reduced: bool) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    maps = sorted({r['map'] for r in agg}, key=lambda m: (FULL['maps'].index(m) if m in FULL['maps'] else 9, m))
    fig, axes = plt.subplots(1, len(maps), figsize=(5.2 * len(maps), 3.8), squeeze=False)
    for ax, m in zip(axes[0], maps):
        for k, method in enumerate(METHODS + DERIVED):
            rs = sorted((r for r in agg if r['map'] == m and r['method'] == method), key=lambda r: r['team_size'])
            if not rs:
                continue
            x = np.array([r['team_size'] for r in rs]) + (k - 2) * 0.06   # small dodge: bars stay readable
            ax.errorbar(x, [r['mean_capture_time'] for r in rs], yerr=[r['ci95'] for r in rs], marker='o',
                        ms=4, capsize=3, color=f'C{k}', label=LABEL[method])   # fixed colour per method
        ax.set_title(m.upper())
        ax.set_xlabel('team size N')
        ax.set_ylabel('mean capture time (moves, T if uncaptured)')
        ax.set_xticks(sorted({r['team_size'] for r in agg}))
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    if reduced:
        fig.suptitle('REDUCED run (see benchmarks.md for what is missing)', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def stage_sentence(agg: List[dict], rows: List[dict], cfg: BenchConfig) -> str:
    """Where STAGE stands against the MILP and the optimistic planner (the targets of the benchmark),
    and how it was trained, from the data and the model cards of this run."""
    by = {(r['map'], r['team_size'], r['method']): r for r in agg}
    cells = sorted(k[:2] for k in by if k[2] == 'stage')
    if not cells:
        return 'STAGE has no results in this run yet, so no comparison can be made.'
    if not any((mm, NN) in cells for (mm, NN, om) in by if om != 'stage'):
        return 'No other method was run in the configurations STAGE was run in, so no comparison can be made.'
    not_lowest = []
    for m, N in cells:
        st = by[(m, N, 'stage')]
        others = [(o['mean_capture_time'], om) for (mm, NN, om), o in by.items()
                  if (mm, NN) == (m, N) and om not in ('stage',) + DERIVED]
        if others and min(others)[0] < st['mean_capture_time']:
            not_lowest.append(f'{m} N={N} ({LABEL[min(others)[1]]} {min(others)[0]:.2f} vs {st["mean_capture_time"]:.2f})')
    mean = lambda m, N, meth: (by[(m, N, meth)]['mean_capture_time'], by[(m, N, meth)]['ci95']) \
        if (m, N, meth) in by else None
    parts = target_clauses('STAGE', [(m, N, by[(m, N, 'stage')]['mean_capture_time'], mean(m, N, 'milp'),
                                      mean(m, N, 'optimistic')) for m, N in cells])
    parts.append('lowest of all methods in ' + (f'every configuration run' if not not_lowest else
                 f'{len(cells) - len(not_lowest)} of {len(cells)}; not lowest in ' + '; '.join(not_lowest)))
    stage_rows = [r for r in rows if r['method'] == 'stage']
    upd = [r.get('updates_run') for r in stage_rows if r.get('updates_run') is not None]
    walls = [float(r['train_wall_s']) / 60 for r in stage_rows if r.get('train_wall_s')]
    tc = _card_train_config(rows)
    how = f'Training: `{os.path.relpath(cfg.train_config, REPO)}`'
    if upd and walls:
        how += f', {min(upd)}-{max(upd)} updates in {min(walls):.0f}-{max(walls):.0f} min per policy (cap {tc.get("max_minutes")} min)'
    dist = [r for r in stage_rows if r.get('distill_wall_s') is not None]
    if dist:
        dw = [float(r['distill_wall_s']) / 60 for r in dist]
        kept0 = sum(r.get('distill_kept_round') == 0 for r in dist)
        how += (f', then {tc.get("distill_rounds")} rounds of lookahead distillation (`stage_planner.learning.distill`) '
                f'in {min(dw):.0f}-{max(dw):.0f} min per policy (no round better than the policy-gradient checkpoint '
                f'on the validation list, so that checkpoint kept, in {kept0} of {len(dist)})')
    cloned = [r for r in stage_rows if (best_point(_curve(r)) or {}).get('update') == 0]
    if cloned:
        start = ('the behaviour-cloned policy' if tc.get('imitation_pretrain_steps') else 'the initial policy')
        how += (f'; the kept (best periodic greedy evaluation) checkpoint is {start} of update 0 for '
                + ', '.join(f'{r["map"]} N={r["team_size"]} s{r["seed"]}' for r in cloned))
    sizes = sorted({n for n, _ in map_sizes(rows).values()})
    on = (f'{sizes[0]}-node map' if len(sizes) == 1 else f'{sizes[0]}-{sizes[-1]} node maps') if sizes else ''
    maps = f' On the {on} the target starts on {prior_support(rows)}.' if on else ''
    return '; '.join(parts) + '. ' + how + curve_sentence(rows) + '.' + maps


def target_clauses(name: str, cells: List[tuple]) -> List[str]:
    """The benchmark's targets for one method, as clauses: ``cells`` are ``(map, N, mean, (MILP mean,
    CI) or None, (optimistic mean, CI) or None)``, all on the same episodes."""
    vs_milp = [(m, N, 'below' if x <= mi[0] else ('inside' if x - mi[0] <= mi[1] else 'above'), x, mi[0])
               for m, N, x, mi, _ in cells if mi is not None]
    vs_opt = [(m, N, 100.0 * (1.0 - x / op[0])) for m, N, x, _, op in cells if op is not None]
    parts = []
    if vs_milp:
        le = sum(v[2] == 'below' for v in vs_milp)
        ci = sum(v[2] == 'inside' for v in vs_milp)
        parts.append(f'{name} vs the MILP: at or below it in {le} of {len(vs_milp)} configurations, above it but inside '
                     f'its 95 % CI in {ci}, above its CI in {len(vs_milp) - le - ci}'
                     + ''.join(f'; {m} N={N} {st:.2f} vs {mi:.2f}' for m, N, how, st, mi in vs_milp if how == 'above'))
    if vs_opt:
        ten = sum(g >= 10.0 for _, _, g in vs_opt)
        parts.append(f'at least 10 % below the optimistic planner in {ten} of {len(vs_opt)} ('
                     + ', '.join(f'{m} N={N} {abs(g):.0f} % {"below" if g >= 0 else "above"}' for m, N, g in vs_opt)
                     + ')')
    return parts


def lookahead_sentence(rows: List[dict], cfg: BenchConfig) -> str:
    """The benchmark's targets for STAGE + lookahead, each configuration against the MILP and the
    optimistic planner on the same first K episodes (K = the lookahead's episodes per seed); '' when
    it was not run."""
    from stage_planner.core.stats import mean_ci95
    cells = []
    for m, N in sorted({(r['map'], r['team_size']) for r in rows if r['method'] in DERIVED}):
        la = [r for r in rows if (r['map'], r['team_size'], r['method']) == (m, N, 'stage_lookahead')]
        K = min(len(r['capture_times']) for r in la)
        ref = {r['method']: r for r in rows if (r['map'], r['team_size']) == (m, N) and r['method'] in ('milp', 'optimistic')}
        same = {meth: mean_ci95(r['capture_times'][:K]) for meth, r in ref.items() if len(r['capture_times']) >= K}
        x = float(np.mean(np.concatenate([np.asarray(r['capture_times'][:K], float) for r in la])))
        cells.append((m, N, x, same.get('milp'), same.get('optimistic')))
    if not cells:
        return ''
    seeds = sorted({r['seed'] for r in rows if r['method'] in DERIVED})
    Ks = sorted({len(r['capture_times']) for r in rows if r['method'] in DERIVED})
    return ('; '.join(target_clauses('STAGE + lookahead', cells))
            + f' (each on the first {Ks[0] if len(Ks) == 1 else f"{Ks[0]}-{Ks[-1]}"} episodes of the list, seeds '
            f'{", ".join(map(str, seeds))}, against the planners on the same episodes; '
            f'`stage_planner.planners.lookahead` with {cfg.lookahead_samples} graphs per candidate move).')


def milp_vs_planners(agg: List[dict]) -> str:
    """Where the MILP's mean is above a shortest-path planner's (same configurations), in one sentence."""
    by = {(r['map'], r['team_size'], r['method']): r['mean_capture_time'] for r in agg}
    worse = [f'{m} N={N} ({LABEL[p]})' for (m, N, meth), v in sorted(by.items()) if meth == 'milp'
             for p in PLANNERS if (m, N, p) in by and by[(m, N, p)] < v]
    if worse:
        return ('it is above a shortest-path planner in ' + ', '.join(worse) + ': the short horizon and the '
                'time limit are the likely cause (not separately verified here).')
    return 'it is below both shortest-path planners in every configuration run.'


def map_sizes(rows: List[dict]) -> Dict[str, tuple]:
    """map name -> (nodes, nodes with target prior > 0), from the result rows."""
    out = {}
    for r in rows:
        if r['map'] not in out:
            if 'num_nodes' in r:
                out[r['map']] = (r['num_nodes'], r['prior_nodes'])
            else:   # rows written before the sizes were stored: the map by name
                topo = topo_for(r.get('map_arg', r['map']), r['team_size'], r['horizon'])
                out[r['map']] = (topo.num_nodes, len(topo.scenario.target_prior))
    return out


def prior_support(rows: List[dict]) -> str:
    """'k of n nodes (map), ...' for the maps in ``rows``: where the target can start."""
    return ', '.join(f'{k} of {n} nodes ({m})' for m, (n, k) in sorted(map_sizes(rows).items()))


def _curve(row: dict) -> List[dict]:
    """The periodic greedy evaluations in a learned row's model card ([] when there are none)."""
    return (_card(row) or {}).get('curve') or []


def best_point(curve: List[dict]) -> Optional[dict]:
    """The curve's best evaluation (the checkpoint training keeps; the earliest on a tie), None if empty."""
    return min(curve, key=lambda e: (e['mean_capture_time'], e['update'])) if curve else None


def curve_sentence(rows: List[dict]) -> str:
    """What the STAGE policies' periodic greedy evaluations (model-card curves) did, in one clause."""
    curves = [c for c in (_curve(r) for r in rows if r['method'] == 'stage') if c]
    if not curves:
        return ''
    best = [best_point(c) for c in curves]
    at_end = sum(b['update'] == c[-1]['update'] for b, c in zip(best, curves))
    drop = [c[-1]['mean_capture_time'] - b['mean_capture_time'] for b, c in zip(best, curves)
            if b['update'] != c[-1]['update']]
    text = (f' (periodic greedy evaluations in the model cards: {at_end} of {len(curves)} STAGE policies were '
            'at their best at the last evaluation')
    if drop:
        text += (f'; in the other {len(drop)} the policy gradient had made the greedy policy worse again after '
                 f'its best evaluation, by {float(np.median(drop)):.1f} moves in the median (the best checkpoint '
                 'is the one kept and evaluated)')
    return text + ')'


def imitation_clause(tc: dict) -> str:
    """How the learned policies' training started, from their TrainConfig (a model card's dict)."""
    if not tc.get('imitation'):
        return ''
    if tc['imitation'] == 'milp':
        return (f' (trained with `imitation: milp`: the receding-horizon MILP\'s actions in its own greedy episodes, '
                f'{tc.get("imitation_pretrain_steps")} behaviour-cloning steps before the first rollout, their '
                f'cross-entropy decaying to 0 over the first {tc.get("imitation_updates")} updates, then the policy '
                'gradient alone; the structure-blind baseline gets the same recipe)')
    return (f' (trained with `imitation: {tc["imitation"]}`: DAgger-style cross-entropy to that planner\'s actions on '
            f'the learner\'s own rollouts for the first {tc.get("imitation_updates")} updates, then the policy '
            'gradient alone; the structure-blind baseline gets the same recipe)')


def distill_clause(tc: dict) -> str:
    """The recipe's last stage, from the learned policies' TrainConfig (a model card's dict)."""
    if not tc.get('distill_rounds'):
        return ''
    return (f'; then the lookahead distillation (`stage_planner.learning.distill`): {tc["distill_rounds"]} DAgger rounds '
            f'in which the rollout lookahead over the policy-gradient checkpoint ({tc.get("distill_samples")} graphs per '
            f'move) labels the states of {tc.get("distill_demo_episodes")} greedy episodes of the current actor, '
            f'{tc.get("distill_steps")} cross-entropy steps each with a KL({tc.get("distill_anchor_kl")} x) anchor to that '
            f'checkpoint, the best round (0: the checkpoint itself) on a {tc.get("distill_val_episodes")}-episode '
            f'validation list of its own seed kept (STAGE only; the structure-blind baseline is not distilled)')


def _card_path(row: dict) -> Optional[str]:
    """The model card of a learned result row's policy (None for planners)."""
    return os.path.join(REPO, row['policy'][:-3] + '.json') if row.get('policy') else None


def _card(row: dict) -> Optional[dict]:
    """The model card of a learned result row's policy, None if there is none or it is unreadable."""
    path = _card_path(row)
    if path is None:
        return None
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _card_train_config(rows: List[dict]) -> dict:
    """The TrainConfig recorded in the first readable STAGE model card of ``rows`` ({} if none)."""
    cards = (_card(r) for r in rows if r['method'] == 'stage')
    return next(((c.get('train_config') or {}) for c in cards if c is not None), {})


def _invocations(cfg: BenchConfig) -> List[dict]:
    ip = os.path.join(cfg.out, 'benchmarks_raw', 'invocations.jsonl')
    if not os.path.isfile(ip):
        return []
    with open(ip) as f:
        return [json.loads(ln) for ln in f if ln.strip()]


def prefix_tables(rows: List[dict], maps, sizes, present) -> List[str]:
    """Every method on the first K episodes of the shared list, K = the fewest any method ran for that
    (map, N) (learned methods: seed 0): a paired comparison on identical episodes."""
    from stage_planner.core.stats import mean_ci95
    L = ['## Same episodes for every method (first K episodes of the shared list)', '',
         'K = the fewest episodes any method ran for that map and team size (learned: seed 0). Same '
         'edge statuses, target starts and target-motion draws for every method.', '']
    for m in maps:
        L += [f'### {m}', '', '| N | K | ' + ' | '.join(LABEL[x] for x in present) + ' |',
              '|---|---|' + '---|' * len(present)]
        for N in sizes:
            rs = {r['method']: r for r in rows if r['map'] == m and r['team_size'] == N and r['seed'] in (None, 0)}
            if not rs:
                continue
            K = min(len(r['capture_times']) for r in rs.values())
            cells = []
            for meth in present:
                if meth not in rs:
                    cells.append('not run')
                    continue
                mean, half = mean_ci95(rs[meth]['capture_times'][:K])
                cells.append(f'{mean:.2f} +- {half:.2f}')
            L.append(f'| {N} | {K} | ' + ' | '.join(cells) + ' |')
        L.append('')
    return L


def paired_table(rows: List[dict], maps, sizes, method: str = 'stage') -> List[str]:
    """``method`` (STAGE by default) minus the MILP and minus the optimistic planner, episode by
    episode on the same episodes (each seed against the planner's run of the same list), mean and 95 %
    CI of the difference: tighter than comparing two unpaired CIs, because the episodes' difficulty
    cancels (seeds pooled as in :func:`aggregate`: each episode counted once, the seeds' spread added)."""
    from stage_planner.core.stats import runs_ci95
    out = []
    for m in maps:
        for N in sizes:
            here = [r for r in rows if r['map'] == m and r['team_size'] == N]
            stage = [r for r in here if r['method'] == method]
            cells = []
            for other in ('milp', 'optimistic'):
                o = next((r for r in here if r['method'] == other), None)
                if not stage or o is None:
                    cells.append('not run')
                    continue
                d = [np.asarray(s['capture_times'][:len(o['capture_times'])], float)
                     - np.asarray(o['capture_times'][:len(s['capture_times'])], float) for s in stage]
                mean, half = runs_ci95(d)
                cells.append(f'{mean:+.2f} +- {half:.2f} ({sum(map(len, d))} pairs, '
                             f'{max(map(len, d))} episodes)')
            if any(c != 'not run' for c in cells):
                out.append(f'| {m} | {N} | ' + ' | '.join(cells) + ' |')
    if not out:
        return []
    name = LABEL[method].split(' (')[0]
    return [f'Paired on the same episodes (negative: {name} is faster):', '',
            f'| map | N | {name} - MILP | {name} - optimistic SP |', '|---|---|---|---|', *out, '']


def row_map_args(row: dict) -> List[str]:
    """``stage-eval``'s map and scenario flags for a raw result row's configuration."""
    return ['--map', row.get('map_arg', row['map']), '--num-robots', str(row['team_size']), '--horizon', str(row['horizon'])]


def record_eval_in_cards(rows: List[dict]) -> None:
    """Write each learned policy's benchmark evaluation into its model card (``eval``), so the card
    under policies/ says how well that checkpoint does; idempotent."""
    from stage_planner.core.evaluate import eval_record, result_of
    for r in rows:
        card = _card(r) if r['method'] in LEARNED else None
        if card is None:
            continue
        path = _card_path(r)
        res = result_of(r['capture_times'], r['capture_rate'])
        ev = eval_record(res, row_map_args(r), ['--policy', r['policy']], r['eval_seed'], r['eval_batch'])
        if card.get('eval') != ev:
            card['eval'] = ev
            with open(path + '.tmp', 'w') as f:
                json.dump(card, f, indent=1)
            os.replace(path + '.tmp', path)


def reduced_reasons(cfg: BenchConfig, rows: List[dict], agg: List[dict]) -> List[str]:
    """Why the results on disk are not the full benchmark (empty: they are). Judged from the results
    kept, not from the invocations that made them: a learned result is kept only when its policy was
    trained with this run's training config (:func:`is_current`), so what remains to check is that
    this config is the default recipe and budget, that every (map, N, method) of the full grid has its
    episodes and seeds, and that every MILP result ran with the default MILP options."""
    default, why = BenchConfig(), []
    if (os.path.realpath(cfg.train_config) != os.path.realpath(default.train_config) or cfg.smoke
            or (cfg.train_updates, cfg.train_minutes, cfg.train_batch) != (None, None, None)):
        why.append('a training config or budget other than the default recipe')
    grid = [(m, N, meth) for m in FULL['maps'] for N in FULL['team_sizes'] for meth in METHODS]
    short = [f'{m} N={N} {LABEL[meth]}' for m, N, meth in grid
             if not any(a['map'] == m and a['team_size'] == N and a['method'] == meth
                        and a['episodes_per_seed'] >= FULL['episodes']
                        and (meth not in LEARNED or (a['seeds'] or 0) >= FULL['seeds']) for a in agg)]
    if short:
        why.append(f'{len(short)} of {len(grid)} configurations missing or short of their episodes or seeds ('
                   + ', '.join(short[:4]) + (', ...' if len(short) > 4 else '') + ')')
    want = {'horizon': default.milp_horizon, 'time_limit': default.milp_time_limit, 'mip_gap': default.milp_gap}
    off = [f'{r["map"]} N={r["team_size"]}' for r in rows if r['method'] == 'milp'
           and any(r.get('milp', {}).get('config', {}).get(k) != v for k, v in want.items())]
    if off:
        why.append('MILP options other than h = %d, %g s per solve, gap %g in %s'
                   % (want['horizon'], want['time_limit'], want['mip_gap'], ', '.join(off)))
    return why


def write_report(cfg: BenchConfig, command: str, wall_s: float, report_only: bool = False) -> None:
    stale: List[str] = []
    rows = load_raw(cfg, stale)
    record_eval_in_cards(rows)
    agg = aggregate(rows)
    milp = [r for r in rows if r['method'] == 'milp' and 'milp' in r]
    os.makedirs(cfg.out, exist_ok=True)
    write_csv(agg, os.path.join(cfg.out, 'benchmarks.csv'))
    reasons = reduced_reasons(cfg, rows, agg)
    write_png(agg, os.path.join(cfg.out, 'benchmarks.png'), bool(reasons))
    mc = machine()
    cpu_s = sum(r['total_s'] for r in rows)
    maps = sorted({r['map'] for r in agg}, key=lambda m: (FULL['maps'].index(m) if m in FULL['maps'] else 9, m))
    sizes = sorted({r['team_size'] for r in agg})
    present = [m for m in METHODS + DERIVED if any(r['method'] == m for r in agg)]
    L = [f'# Benchmarks: mean capture time vs team size ({", ".join(m.upper() for m in maps)})', '']
    if reasons:
        L += ['**REDUCED CONFIGURATION** (not the full 2 maps x team sizes 2-5 x 3 seeds x 1,000 episodes run '
              'with the default training budget and MILP: ' + '; '.join(reasons) + '): see "Invocations" below '
              'for exactly what was run.', '']
    L += ['Mean capture time in moves (uncaptured episodes count T = %d) +- 95%% CI half-width (normal '
          'approximation; a learned method\'s seeds are pooled and, as they ran the same episodes, the CI '
          'counts each episode once and adds the spread between the seeds\' means). Every method sees the '
          'same episodes (a prefix of the shared list when it ran fewer). Lower is better.' % cfg.horizon, '']
    for m in maps:
        L += [f'## {m}', '', '| N | ' + ' | '.join(LABEL[x] for x in present) + ' |',
              '|---|' + '---|' * len(present)]
        for N in sizes:
            cells = []
            for meth in present:
                r = next((a for a in agg if a['map'] == m and a['team_size'] == N and a['method'] == meth), None)
                if r is None:
                    cells.append('not run')
                    continue
                ep = r['episodes_per_seed'] * (r['seeds'] or 1)
                cells.append(f'{r["mean_capture_time"]:.2f} +- {r["ci95"]:.2f} ({ep} ep'
                             + (f', {r["seeds"]} seed{"s" if r["seeds"] != 1 else ""}' if r['seeds'] else '') + ')')
            L.append(f'| {N} | ' + ' | '.join(cells) + ' |')
        L.append('')
    if stale:
        L += [f'Left out: {len(stale)} learned result(s) whose policy was trained with another training config '
              f'than `{os.path.relpath(cfg.train_config, REPO)}` (' + ', '.join(stale) + '); running the benchmark '
              'again trains them with this one.', '']
    L += prefix_tables(rows, maps, sizes, present)
    L += ['## STAGE against the planners', '', stage_sentence(agg, rows, cfg), '']
    L += paired_table(rows, maps, sizes)
    if any(r['method'] in DERIVED for r in rows):
        L += ['## STAGE + lookahead against the planners', '', lookahead_sentence(rows, cfg), '']
        L += paired_table(rows, maps, sizes, 'stage_lookahead')
    if milp:
        solves = sum(r['milp']['solves'] for r in milp)
        L += ['## Caveats', '',
              f'- The MILP is an anchor with a short lookahead (h = {milp[0]["milp"]["config"].get("horizon")}) and '
              f'a {milp[0]["milp"]["config"].get("time_limit")} s budget per solve on a loaded 2-core machine: '
              f'{100.0 * sum(r["milp"]["time_limited"] for r in milp) / max(solves, 1):.0f}% of its solves stopped '
              f'at the time limit and {100.0 * sum(r["milp"]["fallbacks"] for r in milp) / max(solves, 1):.0f}% '
              'had no incumbent (greedy fallback move), so it is not an optimum (the tests check that with a '
              'long enough horizon it reproduces the exact optimum on small graphs); ' + milp_vs_planners(agg),
              '- Episode counts differ by method (' + ', '.join(
                  f'{LABEL[m]} {min(r["episodes"] for r in rows if r["method"] == m)}'
                  + (' per seed' if m in LEARNED + DERIVED else '') for m in present) + '): compare on the '
              'same-episode table; its CIs are correspondingly wider.', '']
    tc = _card_train_config(rows)
    L += ['## Methods', '',
          '- STAGE: `stage_planner.learning.train.train` (counterfactual PG, bi-scale GAT), greedy policy'
          + imitation_clause(tc) + distill_clause(tc)
          + '; '
          'structure-blind: the same trainer with `ablation=structure_blind` (vulnerable edges always '
          'shown UNKNOWN, no mediators). Policies + model cards: `policies/<map>/<method>_n<N>_s<seed>.{pt,json}`.',
          *(['- STAGE + lookahead: `stage_planner.planners.lookahead.LookaheadPolicy` over each STAGE seed\'s '
             'policy-gradient checkpoint: at each team step every robot in turn scores each valid move by continuations of the '
             'policy from the team\'s knowledge (every joint outcome of the unknown edges weighted by its prior '
             f'when there are at most {cfg.lookahead_samples}, else that many prior draws; the target\'s '
             'posterior propagated exactly) and takes the lowest expected capture time; no training.']
            if any(r['method'] in DERIVED for r in rows) else []),
          '- optimistic / conservative SP: `stage_planner.planners.baselines` (greedy belief/(1+distance) goal '
          'assignment, shortest path with unknown edges passable / blocked).',
          '- MILP: `stage_planner.planners.milp_planner.MilpPlanner`, the MESPP program of Asfora, Banfi & Campbell '
          '(RA-L 2020) re-solved every step by HiGHS from the current belief and revealed graph, first move '
          'executed. Objective: minimise sum_{t=1..h} gamma^(t-1) sum_v beta[v,t] (the no-capture mass; with '
          'gamma = 1 this is the expected capture time truncated at the planning horizon h, i.e. maximise the '
          'summed capture probability) + 0.02/N x (mean hop distance from the robots\' final nodes to the '
          'remaining mass) as a tie-breaker; beta[v,t] >= (beta[.,t-1] Gamma)[v] - M[v,t] psi[v,t] with the '
          'tight M = b0 Gamma^t; robots as integer arc flows on G_t (identical robots, no permutation '
          'symmetry). No incumbent within the time limit -> greedy optimistic move (counted below).', '']
    milp = [r for r in rows if r['method'] == 'milp' and 'milp' in r]
    inv = _invocations(cfg)
    learned = [r for r in rows if r['method'] in LEARNED]
    L += ['## Invocations that produced these results (resumable runs add up)', '']
    L += [f'- {i["started_utc"]} UTC: `{i["command"]}`' + (f' ({i["note"]})' if i.get('note') else '')
          for i in inv] or ['- (no invocation log)']
    if milp:
        mcfg = milp[0]['milp'].get('config', {})
        L += ['', f'MILP runs: {sum(r["milp"]["solves"] for r in milp)} HiGHS solves over {len(milp)} configurations '
              f'({sum(r["milp"].get("cache_hits", 0) for r in milp)} further calls answered from the solution cache: '
              'episodes that reached the same knowledge share one solve), '
              f'mean {np.mean([r["milp"]["mean_solve_s"] for r in milp]):.3f} s per solve (model build + solve), '
              f'{sum(r["milp"]["time_limited"] for r in milp)} stopped at the time limit with an incumbent, '
              f'{sum(r["milp"]["fallbacks"] for r in milp)} without one (greedy optimistic fallback move); '
              f'MilpConfig {json.dumps(mcfg)}']
    if learned:
        L += ['', 'Training actually done per learned policy (updates / episodes / wall s): '
              + '; '.join(f'{r["map"]} N={r["team_size"]} {r["method"]} s{r["seed"]}: {r.get("updates_run")} / '
                          f'{r.get("episodes_trained")} / {float(r.get("train_wall_s") or 0):.0f}' for r in learned)]
    if report_only:
        L += ['', '## Compute and machine', '',
              f'- compute: {cpu_s / 60:.1f} process wall-minutes summed over configurations (wall time of each '
              f'configuration in `benchmarks.csv`, column seconds); machine: {mc["nproc"]} cores, '
              f'{mc["cpu_model"]}, Python {mc["python"]} (shared with other work while it ran)',
              f'- report written by `{command}`; per-configuration numbers (seed means, updates run, MILP '
              'solve times and fallbacks): `benchmarks.csv`; figure: `benchmarks.png`; raw capture times and '
              'the MILP config of each run: `benchmarks_raw/`', '']
        with open(os.path.join(cfg.out, 'benchmarks.md'), 'w') as f:
            f.write('\n'.join(L))
        return
    L += ['', '## Configuration (of the invocation that wrote this report)', '',
          f'- command: `{command}`',
          f'- maps {cfg.maps}, team sizes {cfg.team_sizes}, seeds {cfg.seeds}, episodes: planners '
          f'{cfg.k("optimistic")}, MILP {cfg.k("milp")}, learned {cfg.k("stage")} per seed'
          + (f', STAGE + lookahead {cfg.k("stage_lookahead")} per seed ({cfg.lookahead_samples} graphs per move)'
             if 'stage_lookahead' in cfg.methods else '') + f'; eval seed '
          f'{cfg.eval_seed}, eval batch {cfg.eval_batch}, horizon T = {cfg.horizon}',
          f'- training: TrainConfig from `{os.path.relpath(cfg.train_config, REPO)}`'
          + (f', updates overridden to {cfg.train_updates}' if cfg.train_updates else '')
          + (f', max_minutes overridden to {cfg.train_minutes}' if cfg.train_minutes else '')
          + (f', batch_episodes overridden to {cfg.train_batch}' if cfg.train_batch else ''),
          f'- MILP: horizon {cfg.milp_horizon}, time limit {cfg.milp_time_limit} s per solve, absolute gap '
          f'{cfg.milp_gap}, 1 HiGHS thread'
          + (f'; {sum(r["milp"]["solves"] for r in milp)} solves, mean '
             f'{np.mean([r["milp"]["mean_solve_s"] for r in milp]):.3f} s, '
             f'{sum(r["milp"]["time_limited"] for r in milp)} hit the time limit, '
             f'{sum(r["milp"]["fallbacks"] for r in milp)} greedy fallbacks' if milp else ''),
          f'- compute: {cpu_s / 60:.1f} process wall-minutes summed over configurations (this invocation: wall '
          f'{wall_s / 60:.1f} min, {cfg.jobs} job(s)); machine: {mc["nproc"]} cores, {mc["cpu_model"]}, '
          f'Python {mc["python"]} (shared with other work while it ran)',
          '- per-configuration numbers (seed means, updates run, solve times): `benchmarks.csv`; '
          'figure: `benchmarks.png`; raw capture times: `benchmarks_raw/`', '']
    with open(os.path.join(cfg.out, 'benchmarks.md'), 'w') as f:
        f.write('\n'.join(L))


# --------------------------------------------------------------------------- where tasks run
def run_all(cfg: BenchConfig, todo: List[tuple]):
    """Yield ``(task, result)`` as the configurations finish: in this process, a process pool, or on
    Ray; the lookahead configurations once all others are done (they read the STAGE policies)."""
    first = [t for t in todo if t[2] not in DERIVED]
    for part in (first, [t for t in todo if t[2] in DERIVED]):
        if part:
            yield from _run_part(cfg, part)


def _run_part(cfg: BenchConfig, todo: List[tuple]):
    if cfg.ray:
        yield from run_on_ray(cfg, todo)
    elif cfg.jobs == 1:
        for t in todo:
            yield t, run_task(cfg, *t)
    else:
        with cf.ProcessPoolExecutor(cfg.jobs, mp_context=mp.get_context('spawn'), initializer=die_with_parent) as ex:
            futs = {ex.submit(run_task, cfg, *t): t for t in todo}
            for fu in cf.as_completed(futs):
                yield futs[fu], fu.result()


def run_on_ray(cfg: BenchConfig, todo: List[tuple]):
    """One Ray task (1 CPU) per configuration; ``cfg.ray == 'local'`` starts a private instance."""
    import ray   # optional: checked in check()
    local = cfg.ray == 'local'
    ray.init(address=None if local else cfg.ray, num_cpus=cfg.jobs if local else None, include_dashboard=False,
             log_to_driver=False, configure_logging=False)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_task)
        refs = {task.remote(cfg, *t): t for t in todo}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield refs[done[0]], ray.get(done[0])   # a failing task raises here, with its traceback
    finally:
        ray.shutdown()


# --------------------------------------------------------------------------- main
def main(argv=None) -> int:
    try:
        cfg, report_only = parse_args(argv)
    except UsageError as e:
        print(f'run_benchmarks.py: error: {e}', file=sys.stderr)
        return 2
    from stage_planner.learning.checkpoint import CheckpointError   # torch: only once the flags are good
    command = invocation('run_benchmarks.py', argv)
    print('run_benchmarks config: ' + json.dumps(dataclasses.asdict(cfg)), file=sys.stderr)
    t0 = time.time()
    try:   # every existing card is read here, before anything is written
        todo = [] if report_only else [t for t in tasks_for(cfg) if not is_done(cfg, t)]
        waiting = [t for t in todo if t[2] in DERIVED and 'stage' not in cfg.methods
                   and not trained_with(policy_path(cfg, t[0], t[1], 'stage', t[3]), learned_config(cfg, t[0], 'stage', t[3]))]
        todo = [t for t in todo if t not in waiting]
        have = load_raw(cfg)
    except CheckpointError as e:
        print(f'run_benchmarks.py: error: {e} (move that policy and its card away to train it again)',
              file=sys.stderr)
        return 2
    if not report_only:
        os.makedirs(os.path.join(cfg.out, 'benchmarks_raw'), exist_ok=True)
        with open(os.path.join(cfg.out, 'benchmarks_raw', 'invocations.jsonl'), 'a') as f:
            f.write(json.dumps({'command': command, 'started_utc': time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime()),
                                'config': dataclasses.asdict(cfg)}) + '\n')
        print(f'run_benchmarks: {len(todo)} configuration(s) to run, '
              f'{len(tasks_for(cfg)) - len(todo) - len(waiting)} already done', file=sys.stderr)
        if waiting:
            print(f'run_benchmarks: {len(waiting)} lookahead configuration(s) left for later, their STAGE policy not '
                  'trained with this recipe yet (add --methods stage): '
                  + ', '.join(f'{m} N={N} s{sd}' for m, N, _, sd in waiting), file=sys.stderr)
        for t, r in run_all(cfg, todo):
            print(f'  done {t}: {r["mean_capture_time"]:.3f} ({r["total_s"]:.0f} s)', file=sys.stderr, flush=True)
            # a failing configuration raises here, with its traceback: that is a bug, not bad input
        have = load_raw(cfg)
    if not have:
        print(f'run_benchmarks.py: error: no results in {os.path.join(cfg.out, "benchmarks_raw")} to report',
              file=sys.stderr)
        return 1
    write_report(cfg, command, time.time() - t0, report_only)
    print(f'run_benchmarks: wrote {os.path.join(cfg.out, "benchmarks.md")} (+ .csv, .png)', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
