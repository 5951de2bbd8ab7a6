"""The one evaluator: mean capture time of a policy on a map's shared episode list.

Every number in a model card, a results file or the benchmark comes from :func:`evaluate`, so two
methods evaluated with the same ``(seed, batch)`` play exactly the same episodes. Episode list:
batch ``j`` of ``batch`` episodes is reset with ``Scenario(seed=seed * 1000 + j)``, which fixes the
edge statuses, the target's start and every target-motion draw of those episodes whatever the
policy does (common random numbers). The policy's own sampling rng is ``default_rng(seed + 1)``.
The last batch is run full size and cut, so a result depends on ``(seed, batch, episodes)``; the
``stage-eval`` command that reproduces a result is :func:`eval_command`.
"""
from __future__ import annotations

import shlex
import time
from typing import Sequence

import numpy as np

from topo_map.map_model import TopoMap

from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
from stage_planner.core.policy import Policy, play_out
from stage_planner.core.stats import EvalResult, mean_ci95

DEFAULT_BATCH = 1000
MAX_BATCHES = 1000   # batch j uses seed*1000 + j: more batches would replay the next seed's episodes


def episode_seed(seed: int, j: int) -> int:
    """Env seed of batch ``j`` of evaluation seed ``seed``."""
    return int(seed) * 1000 + int(j)


def evaluate(topo: TopoMap, policy: Policy, episodes: int = 1000, seed: int = 0, batch: int = DEFAULT_BATCH,
             greedy: bool = True, swap_capture: bool = False) -> EvalResult:
    """Run ``episodes`` episodes of ``policy`` on ``topo``; mean capture time (uncaptured = T), 95 % CI."""
    for name, v in (('episodes', episodes), ('batch', batch)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise ValueError(f'{name} must be an integer >= 1, got {v!r}')
    B = int(batch)   # full-size batches even for fewer episodes: K episodes are the list's first K
    n_batches = -(-int(episodes) // B)
    if n_batches > MAX_BATCHES:
        raise ValueError(f'{episodes} episodes in batches of {B} need {n_batches} batches (max {MAX_BATCHES}): '
                         f'raise batch')
    t0 = time.perf_counter()
    rng = np.random.default_rng(int(seed) + 1)
    times, caps = [], []
    for env, obs in episode_batches(topo, n_batches, seed, B, swap_capture):
        play_out(env, obs, policy, rng, greedy)
        times.append(env.capture_time.copy())
        caps.append(env.captured.copy())
    ct = np.concatenate(times)[:episodes]
    cap = np.concatenate(caps)[:episodes]
    mean, half = mean_ci95(ct)
    return EvalResult(mean_capture_time=mean, ci95=half, capture_rate=float(cap.mean()), episodes=int(episodes),
                      seconds=time.perf_counter() - t0, capture_times=ct, captured=cap)


def episode_batches(topo: TopoMap, n_batches: int, seed: int, batch: int, swap_capture: bool = False):
    """``(env, obs)`` after the reset of each batch of the list: one env, reset per batch."""
    env = SearchEnv(topo, EnvConfig(batch_size=int(batch), seed=int(seed), swap_capture=swap_capture))
    for j in range(n_batches):
        yield env, env.reset(Scenario(seed=episode_seed(seed, j)))


def episode_list(topo: TopoMap, episodes: int, seed: int, batch: int = DEFAULT_BATCH):
    """What the first ``episodes`` episodes of the list ``(seed, batch)`` start from, as
    :func:`evaluate` plays them: ``target_start [K]`` node indices and ``passable [K, E]`` bool, the
    true status of every edge."""
    starts, passable = [], []
    for env, _ in episode_batches(topo, -(-int(episodes) // int(batch)), seed, batch):
        starts.append(env.target.copy())
        passable.append(env.truth.copy())
    return np.concatenate(starts)[:episodes], np.concatenate(passable)[:episodes].astype(bool)


def eval_command(map_args: Sequence[str], who: Sequence[str], episodes: int, seed: int, batch: int) -> str:
    """The ``stage-eval`` command line that reproduces :func:`evaluate` with these arguments.

    ``map_args``: ``['--map', NAME, ...overrides]``; ``who``: ``['--policy', FILE]`` or ``['--baseline', NAME]``."""
    argv = ['stage-eval', *map_args, *who, '--episodes', str(int(episodes)), '--seed', str(int(seed)),
            '--batch', str(int(batch))]
    return ' '.join(shlex.quote(a) for a in argv)


def eval_record(res: EvalResult, map_args: Sequence[str], who: Sequence[str], seed: int, batch: int) -> dict:
    """What a model card or a results file stores of an evaluation: the numbers and the command
    that reproduces them."""
    return {'mean_capture_time': float(res.mean_capture_time), 'ci95': float(res.ci95),
            'episodes': int(res.episodes), 'capture_rate': float(res.capture_rate), 'seed': int(seed),
            'batch': int(batch), 'evaluator': 'stage_planner.core.evaluate.evaluate',
            'command': eval_command(map_args, who, res.episodes, seed, batch)}


def result_of(capture_times, capture_rate: float, seconds: float = 0.0) -> EvalResult:
    """An :class:`EvalResult` of stored outcomes: ``[K]`` capture times and the capture rate."""
    ct = np.asarray(capture_times)
    mean, half = mean_ci95(ct)
    return EvalResult(mean_capture_time=mean, ci95=half, capture_rate=float(capture_rate), episodes=len(ct),
                      seconds=seconds, capture_times=ct)
