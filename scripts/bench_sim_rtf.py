#!/usr/bin/env python3
"""Real-time factor of the ROS sim_bridge over DDS: writes ``<out>/sim_rtf.md`` + ``sim_rtf.json``.

For each requested ``--time-scales`` value, one mission of the full stack, started exactly as a
user does (``python -m stage_planner.bringup.cli``: map server + one planner per robot + sim_bridge,
one process each, all over DDS), on a fixed scenario (map, team size, policy, seed), so every run
plays the same node sequence (checked against the pure environment's rollout).

Measured from the sim's own episode log (``episode.jsonl``: each team-step record carries
``sim_time``, the simulated seconds the sim clock advanced, and ``wall_time``), from the FIRST team
step record to the LAST one, so process start-up, DDS discovery and the first step are excluded:

* sim-clock RTF = delta sim_time / delta wall_time. The sim node advances its clock by
  time_scale x wall dt on every timer tick, so this equals the requested scale by construction;
  it is reported only as a check.
* achieved RTF = driving sim-seconds / delta wall_time, where driving sim-seconds = the sum over the
  measured team steps of the longest edge driven in the step / robot speed (lockstep: the team
  waits for its slowest robot), i.e. the simulated time the same steps take when planners, DDS and
  the odometry tick cost nothing. This is the figure that stops following the requested scale
  when the planners / DDS / the 20 Hz odometry tick no longer keep up.

    python scripts/bench_sim_rtf.py [--out results] [--time-scales 1 10 50 100 200 500 1000] [--quick]

Needs the ROS environment (AMENT_PREFIX_PATH, RMW_IMPLEMENTATION, a ROS_DOMAIN_ID of its own).
Runs one mission at a time. Exit 0 if every mission was measured, 1 if one was not, 2 bad flags.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from typing import List, Optional

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, 'tests'))   # tests/loopback.py: the pure rollout (a test harness)
PROG = 'bench_sim_rtf.py'
DEFAULT_SCALES = [1.0, 10.0, 50.0, 100.0, 200.0, 500.0, 1000.0]
QUICK_SCALES = [200.0]
KEEP_UP = 0.9            # "keeps up" = achieved RTF >= 90% of the requested scale


class UsageError(Exception):
    pass


def parse_args(argv: Optional[List[str]]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n\n')[0])
    ap.add_argument('--out', default=os.path.join(REPO, 'results'), help='directory for sim_rtf.md / .json')
    ap.add_argument('--map', default='office')
    ap.add_argument('--num-robots', type=int, default=5)
    ap.add_argument('--policy', default='baseline:optimistic', help='baseline:<name> or a checkpoint, every planner')
    ap.add_argument('--seed', type=int, default=28,
                    help='episode seed (default 28: on office with 5 robots and the optimistic planner the '
                         'mission runs 29 team steps, ~276 s of driving)')
    ap.add_argument('--speed', type=float, default=1.0, help='robot speed, m/s (default 1)')
    ap.add_argument('--time-scales', type=float, nargs='+', default=None,
                    help=f'requested sim time scales (default {" ".join(f"{s:g}" for s in DEFAULT_SCALES)})')
    ap.add_argument('--repeats', type=int, default=1, help='missions per time scale (default 1)')
    ap.add_argument('--timeout', type=float, default=0.0,
                    help='wall seconds per mission (default: 90 + 1.5 x the ideal mission time / scale)')
    ap.add_argument('--runs-dir', default='', help='keep every mission\'s output here (default: a temp dir, removed)')
    ap.add_argument('--quick', action='store_true', help=f'smoke run: time scale {QUICK_SCALES[0]:g} only')
    ap.error = lambda msg: (_ for _ in ()).throw(UsageError(msg))
    a = ap.parse_args(argv)
    if a.time_scales is None:
        a.time_scales = list(QUICK_SCALES if a.quick else DEFAULT_SCALES)
    if any(not (math.isfinite(s) and s > 0) for s in a.time_scales):
        raise UsageError(f'--time-scales must all be finite and > 0, got {a.time_scales}')
    if a.num_robots < 1:
        raise UsageError(f'--num-robots must be >= 1, got {a.num_robots}')
    if a.seed < 0:
        raise UsageError(f'--seed must be >= 0, got {a.seed}')
    if not (math.isfinite(a.speed) and a.speed > 0):
        raise UsageError(f'--speed must be > 0, got {a.speed}')
    if a.repeats < 1:
        raise UsageError(f'--repeats must be >= 1, got {a.repeats}')
    if not (math.isfinite(a.timeout) and a.timeout >= 0):
        raise UsageError(f'--timeout must be >= 0 (0 = automatic), got {a.timeout}')
    if not os.path.isdir(a.out):
        raise UsageError(f'--out: directory {a.out} does not exist')
    if not a.policy.startswith('baseline:') and not os.path.isfile(a.policy):
        raise UsageError(f'--policy: no such checkpoint file {a.policy!r}')
    return a


# --------------------------------------------------------------------------- measurement
def driving_seconds(topo, prev: dict, cur: dict, speed: float) -> float:
    """Simulated seconds of one lockstep team step: the longest edge driven / speed."""
    pos = topo.positions()
    d = [float(np.hypot(*(pos[topo.index(cur[n])] - pos[topo.index(prev[n])]))) for n in topo.robot_names]
    return max(d) / speed if d else 0.0


def measure(records: List[dict], topo, speed: float) -> dict:
    """RTF figures from one episode log, from the first team-step record (step >= 1) to the last."""
    steps = [r for r in records if 'robots' in r and 'step' in r]
    end = next((r for r in records if r.get('event') == 'end'), {})
    out = {'state': end.get('state'), 'capture_time': end.get('capture_time'), 'last_step': end.get('step'),
           'node_sequence': [[r['robots'][n] for n in topo.robot_names] for r in steps]}
    team = [r for r in steps if r['step'] >= 1]
    if not steps or 'wall_time' not in steps[0]:
        return {**out, 'measured': False, 'reason': 'no sim_time / wall_time in episode.jsonl (old sim_bridge?)'}
    if len(team) < 2:
        return {**out, 'measured': False, 'reason': f'only {len(team)} team step(s): nothing to measure'}
    a, b = team[0], team[-1]
    wall = b['wall_time'] - a['wall_time']
    sim = b['sim_time'] - a['sim_time']
    drive = sum(driving_seconds(topo, p['robots'], c['robots'], speed) for p, c in zip(team[:-1], team[1:]))
    if wall <= 0:
        return {**out, 'measured': False, 'reason': f'wall time between first and last step is {wall}'}
    return {**out, 'measured': True, 'first_step': a['step'], 'last_measured_step': b['step'],
            'team_steps': b['step'] - a['step'],
            'startup_excluded_s': round(a['wall_time'] - steps[0]['wall_time'], 3),
            'wall_s': round(wall, 4), 'sim_clock_s': round(sim, 3), 'driving_sim_s': round(drive, 3),
            'wall_ms_per_step': round(1e3 * wall / (b['step'] - a['step']), 2),
            'sim_clock_rtf': round(sim / wall, 3), 'achieved_rtf': round(drive / wall, 3),
            'idle_share_of_sim_clock': round(1.0 - drive / sim, 4) if sim > 0 else None}


def run_mission(a, scale: float, run_dir: str, timeout: float) -> dict:
    cmd = [sys.executable, '-m', 'stage_planner.bringup.cli', '--map', a.map, '--num-robots', str(a.num_robots),
           '--policy', a.policy, '--seed', str(a.seed), '--time-scale', f'{scale:g}', '--speed', f'{a.speed:g}',
           '--timing', 'lockstep', '--out', run_dir, '--timeout', f'{timeout:g}']
    load = [round(x, 2) for x in os.getloadavg()]
    t0 = time.monotonic()
    with open(os.path.join(os.path.dirname(run_dir), os.path.basename(run_dir) + '.bringup.log'), 'w') as log:
        try:
            p = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, timeout=timeout + 60, cwd=REPO)
            code = p.returncode
        except subprocess.TimeoutExpired:
            code = None
    total = time.monotonic() - t0
    shown = ['python', '-m', 'stage_planner.bringup.cli'] + cmd[3:]
    return {'requested_time_scale': scale, 'command': ' '.join(shlex.quote(c) for c in shown),
            'bringup_exit': code, 'total_wall_s_incl_startup': round(total, 2), 'loadavg_at_start': load}


# --------------------------------------------------------------------------- report
def fmt(x, nd=1):
    return '-' if x is None else f'{x:.{nd}f}'


def write_md(res: dict, path: str) -> None:
    m = res['machine']
    sc = res['scenario']
    L = ['# sim_bridge real-time factor over DDS', '',
         f'- command: `{res["command"]}`',
         f'- machine: {m["nproc"]} cores, {m["cpu_model"]}, Python {m["python"]}, torch {m["torch"]}; load average '
         f'at start {m["loadavg"]} (per-mission load averages in sim_rtf.json; the machine is shared with other '
         f'work, so absolute numbers are pessimistic)',
         f'- stack: `python -m stage_planner.bringup.cli` (map server + {sc["num_robots"]} planners `{sc["policy"]}` '
         f'+ sim_bridge, one process each, Fast DDS, localhost), timing lockstep, map `{sc["map"]}`, '
         f'{sc["num_robots"]} robots, seed {sc["seed"]}, speed {sc["speed_m_per_s"]:g} m/s, sim odometry tick '
         f'{sc["odom_rate_hz"]:g} Hz; the pure environment plays this scenario in {sc["pure_team_steps"]} team '
         f'steps ({sc["pure_driving_sim_s"]:.1f} driving sim-seconds)',
         '- measured from the sim\'s own `episode.jsonl` (`sim_time`, `wall_time` on every team-step record) '
         'between the FIRST and the LAST team-step record: process start-up, discovery and team step 1 are '
         'excluded (the "start-up excluded" column)',
         '- **achieved RTF** = driving sim-seconds of the measured steps (sum over steps of the longest edge '
         'driven / speed: the simulated time those steps take if planners, DDS and the tick cost nothing) / '
         'wall seconds. **sim-clock RTF** = sim_time advanced / wall seconds: equal to the request by '
         'construction (the node advances its clock by scale x wall dt), shown as a check. '
         '"idle" = the share of the sim clock during which no robot drove (waiting for odometry ticks, '
         'planner decisions, RobotState exchange over DDS).', '',
         '| requested scale | team steps | wall s | ms / step | driving sim-s | achieved RTF | achieved / requested '
         '| sim-clock RTF | idle | start-up excluded s | mission | = pure env |',
         '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in res['runs']:
        if r.get('measured'):
            L.append(f'| {r["requested_time_scale"]:g} | {r["team_steps"]} | {r["wall_s"]:.2f} | '
                     f'{r["wall_ms_per_step"]:.0f} | {r["driving_sim_s"]:.1f} | **{r["achieved_rtf"]:.1f}x** | '
                     f'{r["achieved_rtf"] / r["requested_time_scale"]:.2f} | {r["sim_clock_rtf"]:.1f}x | '
                     f'{100 * r["idle_share_of_sim_clock"]:.0f}% | {r["startup_excluded_s"]:.1f} | '
                     f'{r["state"]} at {r["capture_time"] if r["capture_time"] is not None else r["last_step"]} | '
                     f'{"yes" if r["matches_pure_env"] else "NO"} |')
        else:
            L.append(f'| {r["requested_time_scale"]:g} | - | - | - | - | not measured: {r.get("reason")} | | | | | '
                     f'{r.get("state")} | |')
    s = res['summary']
    L += ['']
    if s['best'] is not None:
        L.append(f'Highest achieved RTF: **{s["best"]["achieved_rtf"]:.1f}x** (requested {s["best"]["requested_time_scale"]:g}, '
                 f'{s["best"]["wall_ms_per_step"]:.0f} ms wall per team step). Highest requested scale the stack '
                 f'keeps up with (achieved >= {KEEP_UP:.0%} of requested): '
                 + (f'**{s["keeps_up_to"]:g}x**.' if s['keeps_up_to'] is not None else '**none of the measured scales**.'))
    else:
        L.append('No mission was measured.')
    L += ['', 'Notes: at low scales the achieved RTF can exceed the request by a few % (negative idle): a planner '
          'takes its node as reached within the map\'s arrival radius and the next goal cuts the corner, so a '
          'step needs up to arrival_radius / speed less than node-to-node driving.']
    bad = [r for r in res['runs'] if r.get('measured') and not r['matches_pure_env']]
    if bad:
        L.append('Runs marked NO in "= pure env" played a different node sequence than the pure environment for '
                 'the same scenario (so they cover a different number of steps): time scale(s) '
                 + ', '.join(f'{r["requested_time_scale"]:g}' for r in bad) + '. The RTF is still measured on the '
                 'steps they ran; the divergence is a runtime finding, not a benchmark error.')
    L += ['', 'The in-process SimCore + planner figure without DDS (1538x) is part (c) of `speed.md`.']
    with open(path, 'w', encoding='utf-8') as f:
        f.write('\n'.join(L) + '\n')


def main(argv: Optional[List[str]] = None) -> int:
    try:
        a = parse_args(argv)
        from topo_map.loader import MapError, ScenarioOverrides, load_map
        try:
            topo = load_map(a.map, ScenarioOverrides(num_robots=a.num_robots))
        except MapError as e:
            raise UsageError(f'--map: {e}') from None
    except UsageError as e:
        print(f'{PROG}: error: {e}', file=sys.stderr)
        return 2
    from loopback import pure_rollout
    from sim_bridge.sim_core import SimConfig, SimScenario
    from stage_planner.core.machine import invocation, machine_info
    from stage_planner.runtime.planner_config import load_policy_spec
    from stage_planner.demo.lab_demo import read_episode_log
    pure = pure_rollout(topo, load_policy_spec(a.policy, topo), SimScenario(seed=a.seed), a.seed)
    pure_drive = sum(driving_seconds(topo, dict(zip(topo.robot_names, p)), dict(zip(topo.robot_names, c)), a.speed)
                     for p, c in zip(pure[:-1], pure[1:]))
    command = invocation(PROG, argv)
    res = {'what': 'sim_bridge real-time factor over DDS (full stack via stage_planner.bringup.cli)',
           'command': command.strip(), 'machine': machine_info(),
           'scenario': {'map': a.map, 'num_robots': len(topo.robot_names), 'policy': a.policy, 'seed': a.seed,
                        'speed_m_per_s': a.speed, 'timing': 'lockstep', 'odom_rate_hz': SimConfig().odom_rate_hz,
                        'pure_team_steps': len(pure) - 1, 'pure_driving_sim_s': round(pure_drive, 3)},
           'keep_up_threshold': KEEP_UP, 'runs': []}
    root = a.runs_dir or tempfile.mkdtemp(prefix='bench_sim_rtf_')
    os.makedirs(root, exist_ok=True)
    ok = True
    try:
        for scale in a.time_scales:
            for rep in range(a.repeats):
                timeout = a.timeout or round(90 + 1.5 * pure_drive / scale, 1)
                run_dir = os.path.join(root, f'scale{scale:g}_r{rep}')
                if os.path.exists(run_dir):
                    shutil.rmtree(run_dir)
                r = run_mission(a, scale, run_dir, timeout)
                m = measure(read_episode_log(os.path.join(run_dir, 'episode.jsonl')), topo, a.speed)
                seq = m.pop('node_sequence')
                r.update(m, repeat=rep, matches_pure_env=seq == pure)
                if a.runs_dir:
                    r['run_dir'] = run_dir
                ok &= bool(r.get('measured'))
                res['runs'].append(r)
                print(f'{PROG}: scale {scale:g}: ' + (f'achieved RTF {r["achieved_rtf"]:.1f}x over {r["team_steps"]} '
                      f'steps / {r["wall_s"]:.2f} wall s ({r["state"]})' if r.get('measured')
                      else f'not measured: {r.get("reason")} (bringup exit {r["bringup_exit"]})'),
                      file=sys.stderr, flush=True)
    finally:
        if not a.runs_dir:
            shutil.rmtree(root, ignore_errors=True)
    meas = [r for r in res['runs'] if r.get('measured')]
    best = max(meas, key=lambda r: r['achieved_rtf']) if meas else None
    keeps = [r['requested_time_scale'] for r in meas if r['achieved_rtf'] >= KEEP_UP * r['requested_time_scale']]
    res['summary'] = {'best': {k: best[k] for k in ('requested_time_scale', 'achieved_rtf', 'wall_ms_per_step')}
                      if best else None,
                      'keeps_up_to': max(keeps) if keeps else None}
    with open(os.path.join(a.out, 'sim_rtf.json'), 'w', encoding='utf-8') as f:
        json.dump(res, f, indent=1)
    write_md(res, os.path.join(a.out, 'sim_rtf.md'))
    print(f'{PROG}: wrote {os.path.join(a.out, "sim_rtf.md")} (+ sim_rtf.json)', file=sys.stderr)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
