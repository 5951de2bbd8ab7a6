"""Summary statistics for evaluation runs.

ci95 is the half-width of a normal-approximation 95% confidence interval of the mean:
1.96 * s / sqrt(k) with s the sample standard deviation (ddof = 1); 0 for fewer than 2 samples.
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
