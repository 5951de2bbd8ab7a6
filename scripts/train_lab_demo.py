#!/usr/bin/env python3
"""Retrain the ten lab-demo policies (seeds 0-9) from one committed config, using every core.

    python scripts/train_lab_demo.py [--seeds 0-9] [--jobs N] [--config FILE] [--out policies/lab_demo]

Each seed is one `stage-train --map lab_demo --seed S --config CONFIG --out OUT/seedS.pt` process
with one torch thread; `--jobs` of them run at once (default: the number of cores). The model card
beside each checkpoint records its wall time, machine and 10,000-episode evaluation.
"""
import argparse
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'ros2_ws', 'src', 'stage_planner', 'config', 'train_lab_demo.yaml')


def seed_list(text: str):
    out = []
    for part in text.split(','):
        a, _, b = part.partition('-')
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--seeds', default='0-9', help='e.g. 0-9 or 0,3,5 (default 0-9)')
    ap.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    ap.add_argument('--config', default=CONFIG)
    ap.add_argument('--out', default=os.path.join(ROOT, 'policies', 'lab_demo'))
    a = ap.parse_args(argv)
    try:
        seeds = seed_list(a.seeds)
    except ValueError:
        ap.error(f'--seeds: expected e.g. 0-9 or 0,3,5, got {a.seeds!r}')
    if a.jobs < 1:
        ap.error(f'--jobs must be >= 1, got {a.jobs}')
    if not os.path.isfile(a.config):
        ap.error(f'--config: no such file {a.config!r}')
    os.makedirs(a.out, exist_ok=True)
    t0 = time.monotonic()

    def train(seed: int) -> int:
        out = os.path.join(a.out, f'seed{seed}.pt')
        cmd = [sys.executable, '-m', 'stage_planner.learning.train', '--map', 'lab_demo', '--seed', str(seed),
               '--config', a.config, '--no-progress', '--out', out]
        with open(os.path.join(a.out, f'seed{seed}.train.log'), 'w') as log:
            rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode
        print(f'seed {seed}: exit {rc} ({time.monotonic() - t0:.0f} s)', flush=True)
        return rc

    with ThreadPoolExecutor(max_workers=a.jobs) as pool:
        codes = list(pool.map(train, seeds))
    print(f'{len(seeds)} policies in {time.monotonic() - t0:.0f} s with {a.jobs} jobs -> {a.out}')
    return 0 if all(c == 0 for c in codes) else 1


if __name__ == '__main__':
    sys.exit(main())
