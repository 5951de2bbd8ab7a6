"""Summary statistics for evaluation runs.

ci95 is the half-width of a normal-approximation 95% confidence interval of the mean:
1.96 * s / sqrt(k) with s the sample standard deviation (ddof = 1); 0 for fewer than 2 samples.
Several runs on one shared episode list: :func:`runs_ci95`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Tuple

import numpy as np

Z95 = 1.959963984540054


def mean_ci95(values) -> Tuple[float, float]:
    """``(mean, ci95 half-width)`` of a 1-D sample (normal approximation)."""
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(x) == 0:
        raise ValueError('mean_ci95: empty sample')
    half = Z95 * x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else 0.0
    return float(x.mean()), float(half)


def runs_ci95(runs, seed_term: bool = True) -> Tuple[float, float]:
    """``(mean, ci95 half-width)`` of the mean over ``runs``: runs[s][e] is run s (a training seed)
    on episode e of one shared list (a run may stop early: a prefix). The mean pools every
    (run, episode) value. The runs share their episodes, so their values are not independent
    samples: the episodes are the sampling unit, and the episode term is ``var_e(y_e) / E`` of the
    per-episode means ``y_e`` over the runs that have episode e. ``seed_term``: add ``var_s(m_s) / S``
    of the runs' own means (the spread between training seeds; conservative, as both terms carry
    part of the residual). Leave it out to ask how much another episode list could move the same
    runs' mean."""
    xs = [np.asarray(r, dtype=np.float64).reshape(-1) for r in runs]
    if not xs or not all(len(x) for x in xs):
        raise ValueError('runs_ci95: a run without episodes')
    E = max(len(x) for x in xs)
    grid = np.full((len(xs), E), np.nan)
    for i, x in enumerate(xs):
        grid[i, :len(x)] = x
    mean = float(np.nanmean(grid))
    var = np.var(np.nanmean(grid, 0), ddof=1) / E if E > 1 else 0.0
    if seed_term and len(xs) > 1:
        var += np.var([x.mean() for x in xs], ddof=1) / len(xs)
    return mean, float(Z95 * np.sqrt(var))


@dataclass
class EvalResult:
    """Outcome of :func:`stage_planner.core.evaluate.evaluate`."""

    mean_capture_time: float          # mean over episodes (uncaptured counts T)
    ci95: float                       # half-width, normal approximation (see module docstring)
    capture_rate: float               # fraction captured before the horizon
    episodes: int
    seconds: float
    capture_times: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))   # [episodes] int
    captured: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, bool))  # [episodes] bool

    def to_dict(self) -> dict:
        return {'mean_capture_time': self.mean_capture_time, 'ci95': self.ci95,
                'capture_rate': self.capture_rate, 'episodes': self.episodes,
                'seconds': round(self.seconds, 3)}
