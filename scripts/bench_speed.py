#!/usr/bin/env python3
"""Speed and scale benchmark (a script, not a timed test): writes ``<out>/speed.md`` + ``speed.json``.

(a) training throughput: environment steps/s (one step = one episode advanced one move) of
    ``SearchEnv`` alone with uniformly random valid actions, and of env + observation + actor forward
    (``LearnedPolicy.act``, untrained STAGE actor of the default TrainConfig), on simple_case and
    office, B = ``--batch`` (256); time-to-quality on simple_case from the training curves in the model
    cards found under ``--cards`` (first wall time at which the greedy mean capture time is within 5% of
    the card's best / the exact optimum).
(b) actor inference latency, B = 1, torch threads 1 and 2, on synthetic planar graphs of 17, 70, 500
    and 2,000 nodes (:func:`synthetic_map`): observation building (``TeamKnowledge.observation``, the
    planner node's path), actor forward (``LearnedPolicy.act`` on a prebuilt observation) and both
    together; median and p99 over ``--reps`` (>= 50) calls. Target: median <= 50 ms at 2,000 nodes.
(d) the speed targets of issue 13 (``--only targets``): one whole training update (rollout of 64
    episodes + critic + actor steps, 1 torch thread, the first update untimed) on simple_case with
    ``train_simple_case.yaml`` and on office (N = 2) with ``bench_train.yaml``, and the wall time of
    the 10,000-episode command ``stage-eval --policy policies/simple_case/p05.pt --passable-prob 0.5
    --map simple_case --episodes 10000`` (a fresh process: imports included), as given and with
    ``OMP_NUM_THREADS=1``. ``--label before`` stores the numbers as the reference (run it with the
    previous code on ``PYTHONPATH``); the report shows the two side by side.
(c) sim_bridge real-time factor with 5 robots: the pure ``sim_bridge.sim_core.SimCore`` driven
    in-process by the optimistic planner through ``TeamKnowledge`` (goals -> ``advance(dt)`` at the
    sim node's odometry rate -> ``RobotState`` -> team step), i.e. simulated seconds per wall second of
    the core + planner compute, WITHOUT DDS (the ROS sim_node over DDS: scripts/bench_sim_rtf.py).

    nice -n 10 python scripts/bench_speed.py [--out results] [--reps 50] [--batch 256] [--quick]
    python scripts/bench_speed.py --only targets [--label before|after] [--target-updates 5]
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import time
from typing import Dict, List

import numpy as np

from stage_planner.core.machine import invocation, machine_info as machine

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class UsageError(Exception):
    pass


# --------------------------------------------------------------------------- helpers


def pct(ms: List[float]) -> Dict[str, float]:
    a = np.asarray(ms)
    return {'median_ms': float(np.median(a)), 'p99_ms': float(np.percentile(a, 99)), 'calls': int(len(a))}


def synthetic_map(n_nodes: int, num_robots: int = 5, seed: int = 0, name: str = ''):
    """A deterministic random planar graph with ``n_nodes`` nodes (grid-like, 2 m spacing).

    A w x h grid (w = ceil(sqrt(n))) truncated to n nodes; a random spanning tree of the grid edges is
    always kept, each other grid edge is kept with probability 0.5 (so degrees vary, max 4); about
    ``max(2, n // 100)`` of the non-tree edges are vulnerable (p = 0.5), so the map stays connected
    when all are blocked (the loader's rule). Robots start at node 1; the target prior is uniform over
    5 nodes far from the start; closed-neighbourhood random-walk target; horizon 30.
    """
    from topo_map.loader import map_from_dict
    rng = np.random.default_rng(seed + n_nodes)
    w = int(np.ceil(np.sqrt(n_nodes)))
    cand = []
    for i in range(n_nodes):
        r, c = divmod(i, w)
        if c + 1 < w and i + 1 < n_nodes:
            cand.append((i, i + 1))
        if i + w < n_nodes:
            cand.append((i, i + w))
    order = rng.permutation(len(cand))
    parent = list(range(n_nodes))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a
    tree, rest = [], []
    for k in order:            # random Kruskal: a uniform-ish random spanning tree of the grid
        a, b = cand[k]
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
            tree.append(cand[k])
        else:
            rest.append(cand[k])
    extra = [e for e in rest if rng.random() < 0.5]
    nv = min(len(extra), max(2, n_nodes // 100))
    vul = extra[:nv]
    edges = sorted(tree + extra)
    far = np.argsort([-(i % w) - (i // w) for i in range(n_nodes)])[:5]
    d = {'format': 'stage_topo_map', 'version': 1, 'name': name or f'synthetic_{n_nodes}', 'frame_id': 'map',
         'nodes': [{'id': i + 1, 'x': 2.0 * (i % w), 'y': 2.0 * (i // w)} for i in range(n_nodes)],
         'edges': [[a + 1, b + 1] for a, b in edges],
         'vulnerable_edges': [{'edge': [a + 1, b + 1], 'p': 0.5} for a, b in vul],
         'scenario': {'robots': [{'name': f'robot{k + 1}', 'start': 1} for k in range(num_robots)],
                      'target_prior': {int(v) + 1: 0.2 for v in far},
                      'target_motion': {'model': 'random_walk'}, 'horizon': 30}}
    return map_from_dict(d, d['name'])


def untrained_policy(static, seed: int = 0):
    import torch
    from stage_planner.learning.learned_policy import LearnedPolicy
    from stage_planner.learning.train import build_models
    from stage_planner.learning.train_config import TrainConfig
    torch.manual_seed(seed)
    actor, _ = build_models(TrainConfig(), static)
    return LearnedPolicy(actor.eval(), static)


# --------------------------------------------------------------------------- (a) throughput
def throughput(map_name: str, batch: int, steps: int, with_actor: bool) -> dict:
    import torch
    from topo_map.loader import load_map
    from stage_planner.core.env import EnvConfig, SearchEnv
    from stage_planner.core.policy import RandomPolicy
    topo = load_map(map_name)
    env = SearchEnv(topo, EnvConfig(batch_size=batch, seed=0))
    pol = untrained_policy(env.static) if with_actor else RandomPolicy()
    rng = np.random.default_rng(0)
    obs = env.reset()
    done_steps, t_env, t_pol = 0, 0.0, 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        if env.done.all():
            ts = time.perf_counter()
            obs = env.reset()
            t_env += time.perf_counter() - ts
        live = int((~env.done).sum())
        ts = time.perf_counter()
        with torch.no_grad():
            a = pol.act(obs, rng, greedy=False)
        t_pol += time.perf_counter() - ts
        ts = time.perf_counter()
        obs, _, _, _ = env.step(a)
        t_env += time.perf_counter() - ts
        done_steps += live
    wall = time.perf_counter() - t0
    return {'map': map_name, 'n': topo.num_nodes, 'robots': len(topo.scenario.robots), 'batch': batch,
            'with_actor': with_actor, 'env_steps': done_steps, 'wall_s': wall,
            'steps_per_s': done_steps / wall, 'env_s': t_env, 'policy_s': t_pol,
            'torch_threads': torch.get_num_threads()}


def trainer_throughput(map_name: str, updates: int, config: str = '', batch: int = 0, workers: int = 1) -> dict:
    """Env steps/s of whole training updates (rollout of B = 64 episodes + critic + actor steps,
    ``stage_planner.learning.train.Trainer``; the first update, which warms up allocators, is not timed).
    ``workers > 1``: data-parallel over that many processes (``TrainConfig.workers``)."""
    import torch
    from topo_map.loader import load_map
    from stage_planner.learning.parallel import Processes
    from stage_planner.learning.train import Trainer
    from stage_planner.learning.train_config import TrainConfig
    base = TrainConfig.from_yaml(config) if config else TrainConfig()
    over = {'map': map_name, 'critic_warmup': 0, 'workers': workers, **({'batch_episodes': batch} if batch else {})}
    cfg = TrainConfig.from_dict(over, base).validate()
    topo = load_map(map_name)
    with Processes(cfg, topo) as procs:
        tr = Trainer(cfg, topo, procs.group)
        procs.group.go()
        tr.update(0)
        steps, t0, each = 0, time.perf_counter(), []
        for k in range(1, updates + 1):
            ts = time.perf_counter()
            procs.group.go()
            steps += tr.update(k)['env_steps']
            each.append(time.perf_counter() - ts)
        wall = time.perf_counter() - t0
        procs.group.finish(tr.actor, tr.critic)
    return {'map': map_name, 'n': topo.num_nodes, 'robots': len(topo.scenario.robots), 'batch': cfg.batch_episodes,
            'what': f'training updates ({os.path.basename(config) or "default TrainConfig"})', 'updates': updates,
            'workers': workers,
            'env_steps': steps, 'wall_s': wall, 'steps_per_s': steps / wall, 's_per_update': wall / updates,
            'median_s_per_update': float(np.median(each)), 's_per_update_each': each,
            'torch_threads': torch.get_num_threads()}


EVAL_TARGET = ['stage-eval', '--policy', 'policies/simple_case/p05.pt', '--passable-prob', '0.5', '--map',
               'simple_case', '--episodes', '10000']
TARGETS = {'train_simple_case': 0.25, 'train_office': 1.2, 'eval_simple_case_10k': 4.0}   # seconds, issue 13


def eval_command_time(omp_threads: str = '') -> dict:
    """Wall time of ``EVAL_TARGET`` (``--json`` added) in a fresh process, and what it printed."""
    env = dict(os.environ)
    if omp_threads:
        env['OMP_NUM_THREADS'] = omp_threads
    t0 = time.perf_counter()
    r = subprocess.run(EVAL_TARGET + ['--json'], cwd=REPO, env=env, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - t0
    if r.returncode:
        raise RuntimeError(f'{" ".join(EVAL_TARGET)} failed: {r.stderr.strip()[-300:]}')
    out = json.loads(r.stdout.strip().splitlines()[-1])
    return {'command': ('OMP_NUM_THREADS=' + omp_threads + ' ' if omp_threads else '') + ' '.join(EVAL_TARGET),
            'wall_s': wall, 'evaluator_s': out['seconds'], 'mean_capture_time': out['mean_capture_time']}


def speed_targets(updates: int, command: str = '', describe: str = '') -> dict:
    """The three numbers of issue 13: s per training update (simple_case, office N = 2) and the wall
    time of the 10,000-episode simple-case evaluation command (as given / with 1 OpenMP thread)."""
    import stage_planner
    cfg_dir = os.path.join(REPO, 'ros2_ws', 'src', 'stage_planner', 'config')
    out = {'package': os.path.dirname(os.path.abspath(stage_planner.__file__)), 'machine': machine(),
           'command': command, 'describe': describe}
    for m, yml in (('simple_case', 'train_simple_case.yaml'), ('office', 'bench_train.yaml')):
        for w in (1, 2):
            r = trainer_throughput(m, updates, os.path.join(cfg_dir, yml), workers=w)
            print(f'target train {m}, {w} worker(s): {r["s_per_update"]:.3f} s/update', file=sys.stderr, flush=True)
            out[f'train_{m}' + ('' if w == 1 else f'_w{w}')] = r
    for key, thr in (('eval_simple_case_10k', ''), ('eval_simple_case_10k_1thread', '1')):
        out[key] = eval_command_time(thr)
        print(f'target {key}: {out[key]["wall_s"]:.2f} s', file=sys.stderr, flush=True)
    return out


def time_to_quality(cards_glob: str) -> List[dict]:
    """From model cards of simple_case policies and the office N=2 benchmark policies: first wall time
    within 5% of the exact optimum (simple_case) or of the best point on the curve (office)."""
    out = []
    for p in sorted(glob.glob(cards_glob, recursive=True)):
        try:
            with open(p) as f:
                card = json.load(f)
        except (OSError, ValueError):
            continue
        if not isinstance(card, dict) or card.get('format') != 'stage_policy':
            continue
        m = card.get('map') or {}
        # simple_case (exact optimum known) and the office N=2 benchmark policies (best on the curve)
        if not card.get('curve') or not (m.get('name') == 'simple_case'
                                         or (m.get('name') == 'office' and m.get('num_robots') == 2)):
            continue
        curve = card['curve']
        opt = (card.get('eval') or {}).get('exact_optimum')
        best = min(r['mean_capture_time'] for r in curve)
        ref = opt if opt else best
        hit = next((r for r in curve if r['mean_capture_time'] <= 1.05 * ref), None)
        out.append({'card': os.path.relpath(p, REPO) if p.startswith(REPO) else p,
                    'curve': [{k: r[k] for k in ('update', 'episodes', 'mean_capture_time', 'wall_s')} for r in curve],
                    'reference': 'exact optimum' if opt else 'best on curve',
                    'reference_value': ref, 'best_on_curve': best,
                    'wall_s_to_within_5pct': hit['wall_s'] if hit else None,
                    'episodes_to_within_5pct': hit['episodes'] if hit else None,
                    'total_wall_s': card.get('wall_time_s'),
                    'threads': ((card.get('train_config') or {}).get('threads'))})
    return out


def train_to_quality(minutes: float, out_dir: str) -> dict:
    """Train STAGE on simple_case for ``minutes`` (default TrainConfig otherwise, 1 thread) and read the
    time-to-quality off its greedy curve against the exact optimum (stationary target)."""
    from topo_map.loader import load_map
    from stage_planner.learning.checkpoint import save_policy
    from stage_planner.planners.exact import ExactPlanner
    from stage_planner.learning.train import train
    from stage_planner.learning.train_config import TrainConfig
    topo = load_map('simple_case')
    opt = ExactPlanner(topo).optimal_mean_capture_time()
    cfg = TrainConfig(map='simple_case', max_minutes=minutes, updates=100_000, eval_every=5,
                      eval_episodes=200).validate()
    res = train(cfg, topo, progress=False, log=lambda s: None)
    import tempfile   # the policy itself is not a deliverable: its curve goes into speed.json
    path = os.path.join(tempfile.mkdtemp(prefix='bench_speed_'), 'simple_case_stage.pt')
    save_policy(path, res['trainer'].actor, topo, cfg, wall_time_s=res['wall_time'],
                eval_result={'exact_optimum': opt}, curve=res['curve'],
                extra={'updates_run': res['updates_run'], 'trained_by': 'scripts/bench_speed.py'})
    return {'card': path, 'minutes': minutes, 'updates_run': res['updates_run'], 'exact_optimum': opt}


# --------------------------------------------------------------------------- (b) latency
def latency(n_nodes: int, threads: int, reps: int, robots: int = 5) -> dict:
    import torch
    from stage_planner.core.env import TeamKnowledge
    from stage_planner.core.observation import MapStatic
    torch.set_num_threads(threads)
    topo = synthetic_map(n_nodes, robots)
    static = MapStatic.from_topo(topo)
    tk = TeamKnowledge(static, static.robot_starts)
    pol = untrained_policy(static)
    rng = np.random.default_rng(0)
    obs = tk.observation()
    for _ in range(3):                      # warm-up (allocator, lazy init)
        pol.act(obs, rng)
    t_obs, t_act, t_both = [], [], []
    with torch.no_grad():
        for _ in range(reps):
            ts = time.perf_counter()
            obs = tk.observation()
            t_obs.append((time.perf_counter() - ts) * 1e3)
            ts = time.perf_counter()
            pol.act(obs, rng)
            t_act.append((time.perf_counter() - ts) * 1e3)
            ts = time.perf_counter()
            pol.act(tk.observation(), rng)
            t_both.append((time.perf_counter() - ts) * 1e3)
    return {'n': n_nodes, 'edges': static.E, 'vulnerable': int(static.vulnerable.sum()), 'robots': robots,
            'threads': threads, 'observation': pct(t_obs), 'actor': pct(t_act), 'total': pct(t_both)}


# --------------------------------------------------------------------------- (c) sim RTF
def sim_rtf(robots: int = 5, episodes: int = 3, map_name: str = 'office', odom_rate_hz: float = 20.0) -> dict:
    """Simulated seconds per wall second of SimCore + planner, in-process (no DDS)."""
    try:
        from sim_bridge.sim_core import SimConfig, SimCore, SimScenario  # noqa: F401
    except Exception as e:  # the sim bridge has not landed (or is broken): report, do not fail
        return {'measured': False, 'reason': f'sim_bridge.sim_core not importable: {type(e).__name__}: {e}'}
    from stage_msgs_py.codec import RobotState
    from topo_map.loader import ScenarioOverrides, load_map
    from stage_planner.planners.baselines import OptimisticPlanner
    from stage_planner.core.env import TeamKnowledge
    from stage_planner.core.observation import MapStatic
    topo = load_map(map_name, ScenarioOverrides(num_robots=robots))
    static = MapStatic.from_topo(topo)
    pl = OptimisticPlanner()
    dt = 1.0 / odom_rate_hz
    sim_s, wall_s, steps, ticks, results = 0.0, 0.0, 0, 0, []
    for ep in range(episodes):
        scen = SimScenario(seed=ep)
        cfg = SimConfig(map=map_name, num_robots=robots, seed=ep)
        t0 = time.perf_counter()
        core = SimCore(topo, scen, cfg, now=0.0)
        names = list(topo.robot_names)
        known = core.env.knowledge.status[0]
        tk = TeamKnowledge(static, static.robot_starts,
                           [(int(e), bool(known[e] == 1)) for e in np.flatnonzero(static.vulnerable & (known != 0))])
        sim_t = 0.0
        while core.state == 'running' and steps < 10_000:
            a = pl.act(tk.observation(), None)[0]
            goal_nodes = static.action_nodes(tk.positions[None])[0][np.arange(robots), a]
            for name, g in zip(names, goal_nodes):
                x, y = core.pos[g]
                core.set_goal(name, float(x), float(y))
            moving = set(names)
            while moving and sim_t < 1e5:
                arrived = core.advance(dt * cfg.time_scale)
                sim_t += dt * cfg.time_scale
                ticks += 1
                for name in names:              # probes/odometry are what the node publishes each tick
                    core.odom(name)
                moving -= set(arrived)
                moving -= {n for n, g in zip(names, goal_nodes) if core.robots[n].node == g and core.robots[n].at_node}
            step = tk.t + 1
            for name, g in zip(names, goal_nodes):
                core.on_robot_state(RobotState(robot=name, node=int(topo.node_ids[g]), goal=int(topo.node_ids[g]),
                                               step=step, mode='arrived', alive=True, stamp=sim_t), now=sim_t)
            reveals = []
            for e in np.flatnonzero(core.env.knowledge.status[0] != tk.status):
                reveals.append((int(e), bool(core.env.knowledge.status[0][e] == 1)))
            tk.apply_step(goal_nodes, reveals)
            steps += 1
        wall_s += time.perf_counter() - t0
        sim_s += sim_t
        results.append({'episode_seed': ep, 'state': core.state, 'capture_time': core.capture_time,
                        'sim_s': sim_t})
    return {'measured': True, 'what': 'SimCore + optimistic planner in-process, no DDS', 'map': map_name,
            'robots': robots, 'odom_rate_hz': odom_rate_hz, 'speed_m_per_s': SimConfig().speed,
            'episodes': results, 'team_steps': steps, 'ticks': ticks, 'sim_s': sim_s, 'wall_s': wall_s,
            'real_time_factor': sim_s / wall_s if wall_s > 0 else float('inf')}


# --------------------------------------------------------------------------- report
def write_md(res: dict, path: str) -> None:
    L = ['# Speed and scale', '', f'- command: `{res["command"]}`',
         f'- machine: {res["machine"]["nproc"]} cores, {res["machine"]["cpu_model"]}, Python '
         f'{res["machine"]["python"]}, torch {res["machine"]["torch"]}; load average at start '
         f'{res["machine"]["loadavg"]} (the machine was shared with other work: absolute numbers '
         f'are pessimistic)', '', '## (a) Training throughput (env steps/s = episodes x moves per second)', '',
         '| map | n | N | B | what | env steps/s | env s | policy s |'
         + (' previous env steps/s |' if (res.get('previous') or {}).get('throughput') else ''),
         '|---|---|---|---|---|---|---|---|' + ('---|' if (res.get('previous') or {}).get('throughput') else '')]
    prev_tp = {(r['map'], r['with_actor']): r for r in (res.get('previous') or {}).get('throughput') or []}
    for r in res['throughput']:
        p = prev_tp.get((r['map'], r['with_actor']))
        L.append(f'| {r["map"]} | {r["n"]} | {r["robots"]} | {r["batch"]} | '
                 f'{"env + obs + actor forward" if r["with_actor"] else "env alone, random actions"} | '
                 f'{r["steps_per_s"]:.0f} | {r["env_s"]:.2f} | {r["policy_s"]:.2f} |'
                 + (f' {p["steps_per_s"]:.0f} |' if p else (' - |' if prev_tp else '')))
    if res.get('trainer'):
        prev = {r['map']: r for r in (res.get('previous') or {}).get('trainer') or []}
        L += ['', 'Whole training updates (rollout + critic + actor steps, `Trainer.update`, 1 torch thread)'
              + ('; "previous": the run this one replaced' if prev else '') + ':', '',
              '| map | n | N | B | config | updates timed | env steps/s | s / update |'
              + (' previous s / update |' if prev else ''), '|---|---|---|---|---|---|---|---|' + ('---|' if prev else '')]
        for r in res['trainer']:
            p = prev.get(r['map'])
            L.append(f'| {r["map"]} | {r["n"]} | {r["robots"]} | {r["batch"]} | {r["what"]} | {r["updates"]} | '
                     f'{r["steps_per_s"]:.0f} | {r["s_per_update"]:.2f} |' + (f' {p["s_per_update"]:.2f} |' if prev and p
                                                                          else (' - |' if prev else '')))
    L += ['', 'Time to quality on simple_case and office (N = 2): first point of the greedy training curve (model '
          'cards under policies/, and with `--train-minutes` a run trained by this script, card in a temp dir, '
          'curve in speed.json) within 25 / 10 / 5% of the exact optimum (simple_case) or of the best point on '
          'the curve (office: no optimum is known; the planners\' scores are in benchmarks.md); wall times include '
          'the periodic evaluations:', '']
    if res['time_to_quality']:
        for r in res['time_to_quality']:
            ref, curve = r['reference_value'], r.get('curve') or []
            marks = []
            for tol in (0.25, 0.10, 0.05):
                hit = next((c for c in curve if c['mean_capture_time'] <= (1 + tol) * ref), None)
                marks.append(f'within {int(tol * 100)}%: ' + (f'{hit["wall_s"]:.0f} s / {hit["episodes"]} episodes'
                                                              if hit else 'not reached'))
            L.append(f'- `{r["card"]}`: reference = {r["reference"]} {ref:.3f}; best greedy on the curve '
                     f'{r["best_on_curve"]:.3f}; ' + '; '.join(marks)
                     + f' (training wall {float(r["total_wall_s"] or 0):.0f} s, {r["threads"]} torch thread(s)'
                     + (', trained by this script with the default TrainConfig)' if not r['card'].startswith('policies')
                        else ')'))
    else:
        L.append('- not available: no simple_case model card with a training curve was found '
                 f'(searched `{res["cards_glob"]}`).')
    L += ['', f'## (b) Actor inference latency, B = 1, {res["latency"][0]["robots"] if res["latency"] else "?"} '
          'robots, untrained default actor (ms)', '',
          '| nodes | edges | threads | observation median / p99 | actor median / p99 | total median / p99 |'
          + (' previous total median |' if (res.get('previous') or {}).get('latency') else ''),
          '|---|---|---|---|---|---|' + ('---|' if (res.get('previous') or {}).get('latency') else '')]
    prev_lat = {(r['n'], r['threads']): r for r in (res.get('previous') or {}).get('latency') or []}
    for r in res['latency']:
        p = prev_lat.get((r['n'], r['threads']))
        L.append(f'| {r["n"]} | {r["edges"]} | {r["threads"]} | {r["observation"]["median_ms"]:.2f} / '
                 f'{r["observation"]["p99_ms"]:.2f} | {r["actor"]["median_ms"]:.2f} / {r["actor"]["p99_ms"]:.2f} | '
                 f'{r["total"]["median_ms"]:.2f} / {r["total"]["p99_ms"]:.2f} |'
                 + (f' {p["total"]["median_ms"]:.2f} |' if p else (' - |' if prev_lat else '')))
    big = [r for r in res['latency'] if r['n'] == 2000]
    if big:
        ok = all(r['total']['median_ms'] <= 50 for r in big)
        L += ['', f'Target (median <= 50 ms at 2,000 nodes, observation + actor): '
              f'**{"met" if ok else "NOT met"}** ('
              + ', '.join(f'{r["threads"]} thread(s): {r["total"]["median_ms"]:.1f} ms' for r in big) + ').']
    L += ['', '## (c) sim_bridge real-time factor, 5 robots', '']
    s = res['sim']
    if s.get('measured'):
        L.append(f'- {s["what"]}, {s["map"]}, odometry tick {1 / s["odom_rate_hz"]:.3f} s, speed '
                 f'{s["speed_m_per_s"]} m/s: {s["sim_s"]:.0f} simulated s in {s["wall_s"]:.2f} wall s over '
                 f'{len(s["episodes"])} episodes ({s["team_steps"]} team steps, {s["ticks"]} ticks): '
                 f'**RTF {s["real_time_factor"]:.0f}x**. The ROS sim_node over DDS (5 planners, map server, timers) '
                 'is measured by `scripts/bench_sim_rtf.py`: `sim_rtf.md`.')
    else:
        L.append(f'- not measured: {s.get("reason")}')
    L += targets_md(res.get('targets') or {})
    with open(path, 'w') as f:
        f.write('\n'.join(L) + '\n')


def targets_md(t: dict) -> List[str]:
    """Section (d): the issue-13 targets, the reference run ('before') beside the current one."""
    if not t:
        return []
    runs = [k for k in ('before', 'after') if k in t]
    L = ['', '## (d) Speed targets (issue 13)', '',
         'Whole training update = rollout of 64 episodes + critic + actor steps, 1 torch thread, mean of '
         f'{(t.get(runs[-1]) or {}).get("train_office", {}).get("updates", "?")} updates after an untimed one; '
         'evaluation = the command in a fresh process (imports included), wall time.', '',
         '| target | goal | ' + ' | '.join(runs) + ' |', '|---|---|' + '---|' * len(runs)]
    rows = (('train_simple_case', 'simple_case update (train_simple_case.yaml)', 's_per_update'),
            ('train_simple_case_w2', 'the same, `--workers 2` (both cores, data-parallel)', 's_per_update'),
            ('train_office', 'office N=2 update (bench_train.yaml)', 's_per_update'),
            ('train_office_w2', 'the same, `--workers 2` (both cores, data-parallel)', 's_per_update'),
            ('eval_simple_case_10k', '`' + ' '.join(EVAL_TARGET) + '`', 'wall_s'),
            ('eval_simple_case_10k_1thread', 'the same with `OMP_NUM_THREADS=1`', 'wall_s'))
    for key, what, field in rows:
        goal = TARGETS.get(key.replace('_w2', ''), TARGETS['eval_simple_case_10k'])
        vals = []
        for r in runs:
            v = (t[r].get(key) or {}).get(field)
            vals.append('-' if v is None else f'{v:.2f} s' + (f' (median {t[r][key]["median_s_per_update"]:.2f})'
                                                               if 'median_s_per_update' in t[r][key] else ''))
        L.append(f'| {what} | <= {goal} s | ' + ' | '.join(vals) + ' |')
    L.append('')
    for r in runs:
        m = t[r].get('machine') or {}
        ev = t[r].get('eval_simple_case_10k') or {}
        L.append(f'- {r}: {t[r].get("describe") or "package"} (`{t[r].get("package")}`), `{t[r].get("command")}`; '
                 f'CPU {m.get("cpu_model")}, load average at start {m.get("loadavg")}; mean capture time of the evaluation '
                 f'{ev.get("mean_capture_time")}; evaluator seconds (as given / 1 thread) '
                 f'{ev.get("evaluator_s", float("nan")):.2f} / '
                 f'{(t[r].get("eval_simple_case_10k_1thread") or {}).get("evaluator_s", float("nan")):.2f}')
    L += ['', 'The two columns ran on whatever machine of this kind the session had (CPU named above): a '
          'different CPU moves every number, so a ratio across the columns mixes the code\'s gain with the CPU\'s.',
          '', 'Without `OMP_NUM_THREADS` torch runs 2 intra-op threads on this 2-core machine; while other jobs '
          'keep the second core busy, every multi-threaded op waits for it, which dominates small forwards '
          '(the evaluator after de-duplication, B = 1 latency with 2 threads in (b)).']
    return L


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='bench_speed.py', description='Speed and scale benchmark.')
    ap.add_argument('--out', default=os.path.join(REPO, 'results'))
    ap.add_argument('--reps', type=int, default=50)
    ap.add_argument('--batch', type=int, default=256)
    ap.add_argument('--steps', type=int, default=60, help='env steps per throughput measurement')
    ap.add_argument('--sizes', type=int, nargs='+', default=[17, 70, 500, 2000])
    ap.add_argument('--threads', type=int, nargs='+', default=[1, 2])
    ap.add_argument('--cards', default=os.path.join(REPO, 'policies', '**', '*.json'), help='glob for model cards')
    ap.add_argument('--train-minutes', type=float, default=0.0,
                    help='also train STAGE on simple_case this long and measure time-to-quality (0: read cards)')
    ap.add_argument('--only', nargs='+', choices=['throughput', 'latency', 'sim', 'targets'],
                    help='run only these parts (the others are kept from an existing speed.json); '
                         'targets (the issue-13 numbers) only runs when named')
    ap.add_argument('--label', choices=['before', 'after'], default='after',
                    help='targets: store the numbers as the reference (before) or the current run (after)')
    ap.add_argument('--target-updates', type=int, default=5, help='targets: training updates timed per map')
    ap.add_argument('--describe', default='', help='targets: what code was measured (shown in the report)')
    ap.add_argument('--report-only', action='store_true', help='rewrite speed.md from the existing speed.json')
    ap.add_argument('--quick', action='store_true', help='tiny run (tests): B=16, 5 steps, sizes 17 70, 5 reps')
    ap.error = lambda msg: (_ for _ in ()).throw(UsageError(msg))
    try:
        a = ap.parse_args(argv)
        if a.quick:
            a.batch, a.steps, a.sizes, a.reps, a.threads = 16, 5, [17, 70], 5, [1]
        elif a.reps < 50:
            raise UsageError(f'--reps must be >= 50 for a p99, got {a.reps}')
        if a.train_minutes < 0:
            raise UsageError(f'--train-minutes must be >= 0, got {a.train_minutes}')
        if a.target_updates < 1:
            raise UsageError(f'--target-updates must be >= 1, got {a.target_updates}')
        if a.batch < 1 or a.steps < 1 or a.reps < 1 or any(n < 4 for n in a.sizes) or any(t < 1 for t in a.threads):
            raise UsageError('--batch, --steps, --reps, --threads must be >= 1 and --sizes >= 4')
        if not os.path.isdir(a.out):
            raise UsageError(f'--out: directory {a.out} does not exist')
    except UsageError as e:
        print(f'bench_speed.py: error: {e}', file=sys.stderr)
        return 2
    if a.report_only:
        path = os.path.join(a.out, 'speed.json')
        if not os.path.isfile(path):
            print(f'bench_speed.py: error: --report-only: {path} does not exist', file=sys.stderr)
            return 2
        with open(path) as f:
            write_md(json.load(f), os.path.join(a.out, 'speed.md'))
        return 0
    import torch
    command = invocation('bench_speed.py', argv)
    res = {'command': command, 'machine': machine(), 'cards_glob': os.path.relpath(a.cards, REPO)}
    parts = set(a.only or ['throughput', 'latency', 'sim'])
    old_json = os.path.join(a.out, 'speed.json')
    if a.only and os.path.isfile(old_json):
        with open(old_json) as f:
            prev = json.load(f)
        for k in ('throughput', 'trainer', 'time_to_quality', 'latency', 'sim', 'targets', 'previous'):
            if k in prev:
                res[k] = prev[k]
        for k, part in (('throughput', 'throughput'), ('trainer', 'throughput'), ('latency', 'latency')):
            if part in parts and k in prev:     # re-measured parts keep the replaced numbers beside them
                res.setdefault('previous', {})[k] = prev[k]
        res['command'] = prev.get('command', '') + ' ; then ' + command
        res['machine_previous_parts'] = prev.get('machine')
    torch.set_num_threads(1)
    if 'throughput' in parts:
        res['throughput'] = []
        for m in ('simple_case', 'office'):
            for wa in (False, True):
                r = throughput(m, a.batch, a.steps, wa)
                print(f'throughput {m} actor={wa}: {r["steps_per_s"]:.0f} steps/s', file=sys.stderr, flush=True)
                res['throughput'].append(r)
        cfg_dir = os.path.join(REPO, 'ros2_ws', 'src', 'stage_planner', 'config')
        res['trainer'] = []
        for m, yml in (('simple_case', 'train_simple_case.yaml'), ('office', 'bench_train.yaml')):
            r = trainer_throughput(m, 1 if a.quick else 5, os.path.join(cfg_dir, yml), batch=8 if a.quick else 0)
            print(f'trainer {m}: {r["s_per_update"]:.2f} s/update', file=sys.stderr, flush=True)
            res['trainer'].append(r)
        if a.train_minutes:
            tq = train_to_quality(a.train_minutes, a.out)
            print(f'trained simple_case for {a.train_minutes} min: {tq["updates_run"]} updates', file=sys.stderr)
            res['time_to_quality'] = time_to_quality(tq['card'][:-3] + '.json')
        else:
            res['time_to_quality'] = time_to_quality(a.cards)
    if 'latency' in parts:
        res['latency'] = []
        for n in a.sizes:
            for th in a.threads:
                r = latency(n, th, a.reps)
                print(f'latency n={n} threads={th}: total median {r["total"]["median_ms"]:.1f} ms', file=sys.stderr,
                      flush=True)
                res['latency'].append(r)
        torch.set_num_threads(1)
    if 'targets' in parts:
        res.setdefault('targets', {})[a.label] = speed_targets(
            a.target_updates, ('PYTHONPATH=' + os.environ['PYTHONPATH'] + ' ' if os.environ.get('PYTHONPATH') else '')
            + command, a.describe)
    if 'sim' in parts:
        res['sim'] = sim_rtf(episodes=1 if a.quick else 3)
        print(f'sim: {res["sim"].get("real_time_factor", res["sim"].get("reason"))}', file=sys.stderr)
    for k, v in (('throughput', []), ('trainer', []), ('time_to_quality', []), ('latency', []), ('sim', {'measured': False, 'reason': 'not run'})):
        res.setdefault(k, v)
    with open(os.path.join(a.out, 'speed.json'), 'w') as f:
        json.dump(res, f, indent=1, default=float)
    write_md(res, os.path.join(a.out, 'speed.md'))
    print(f'bench_speed: wrote {os.path.join(a.out, "speed.md")} (+ speed.json)', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
