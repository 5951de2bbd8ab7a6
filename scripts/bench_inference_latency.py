"""Inference latency of the learned actor on synthetic grid maps (``results/inference_latency.md``).

    python scripts/bench_inference_latency.py [THREADS]

Median / p90 wall time of ``LearnedPolicy.act`` (B = 1, untrained weights, observation prebuilt)
and of building the observation, for 17 / 70 / 500 / 2000-node grids.
"""
import sys
import time

import numpy as np
import torch

from topo_map.loader import map_from_dict

from stage_planner.core.env import EnvConfig, SearchEnv
from stage_planner.learning.learned_policy import LearnedPolicy
from stage_planner.learning.models import build_models
from stage_planner.learning.train_config import TrainConfig


def grid_map(n_nodes: int, num_robots: int = 3, vulnerable_every: int = 25, name: str = 'bench_grid'):
    """A synthetic ~square grid TopoMap with ``n_nodes`` nodes (benchmark helper, not a shipped map)."""
    w = max(2, int(round(n_nodes ** 0.5)))
    ids = list(range(1, n_nodes + 1))
    nodes = [{'id': i, 'x': float(((i - 1) % w) * 2.0), 'y': float(((i - 1) // w) * 2.0)} for i in ids]
    edges = []
    for i in ids:
        r, c = divmod(i - 1, w)
        if c + 1 < w and i + 1 <= n_nodes:
            edges.append([i, i + 1])
        if i + w <= n_nodes:
            edges.append([i, i + w])
    vul = [{'edge': e, 'p': 0.5} for k, e in enumerate(edges) if k % vulnerable_every == 0]
    d = {'format': 'stage_topo_map', 'version': 1, 'name': name, 'frame_id': 'map', 'arrival_radius': 0.3,
         'nodes': nodes, 'edges': edges, 'vulnerable_edges': vul,
         'scenario': {'robots': [{'name': f'robot{k + 1}', 'start': 1 + k} for k in range(num_robots)],
                      'target_prior': {n_nodes: 0.5, n_nodes - 1: 0.5},
                      'target_motion': {'model': 'random_walk'}, 'horizon': 4 * w}}
    return map_from_dict(d, name)


def inference_latency(n_nodes: int, reps: int = 20, num_robots: int = 3, hidden: int = 32, heads: int = 2,
                      seed: int = 0) -> dict:
    """Median / p90 wall time (ms) of ``LearnedPolicy.act`` (B = 1, untrained weights, obs prebuilt)
    and of building the observation, on :func:`grid_map`."""
    topo = grid_map(n_nodes, num_robots)
    env = SearchEnv(topo, EnvConfig(batch_size=1, seed=seed))
    obs = env.reset()
    torch.manual_seed(seed)
    actor, _ = build_models(TrainConfig(hidden=hidden, heads=heads), env.static)
    pol = LearnedPolicy(actor, env.static)
    rng = np.random.default_rng(seed)
    pol.act(obs, rng)
    ts, tb = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        pol.act(obs, rng)
        ts.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        env.knowledge.observation()
        tb.append((time.perf_counter() - t0) * 1e3)
    ts.sort()
    tb.sort()
    return {'n': n_nodes, 'robots': num_robots, 'act_median_ms': ts[len(ts) // 2],
            'act_p90_ms': ts[int(0.9 * (len(ts) - 1))], 'obs_median_ms': tb[len(tb) // 2],
            'threads': torch.get_num_threads()}


if __name__ == '__main__':
    torch.set_num_threads(int(sys.argv[1]) if len(sys.argv) > 1 else 1)
    for n in (17, 70, 500, 2000):
        print(inference_latency(n))
