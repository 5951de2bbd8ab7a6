#!/usr/bin/env python3
"""Decision latency of the STAGE planner: the odometry message that completes an arrival ->
the goal_pose for the next step published (observation + policy + goal included).

Default (``--mode pure``): the planner cores and the sim core in one process
(:class:`Loopback` of tests/loopback.py), timing ``PlannerCore.on_odom`` calls that end in a goal,
over many episodes. ``--mode dds``: the real nodes over DDS (stage-bringup), reading each
planner's own ``decision latency`` log lines (odometry callback entry -> goal published).

    python scripts/bench_decision_latency.py --map office --num-robots 4 --decisions 400
    python scripts/bench_decision_latency.py --map office --num-robots 4 --mode dds --episodes 2

Prints one JSON object: median / p99 / max ms, the number of decisions, the machine and the command.
In lockstep only the LAST robot to arrive decides on its own odometry (the others decide when its
RobotState arrives), so --timing async is the default here: every decision is odometry-triggered.
"""
import argparse
import glob
import json
import os
import re
import sys
import tempfile
import time

import numpy as np

from stage_planner.core.machine import machine_info as machine

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'tests'))  # loopback




def make_policy(spec: str, topo, lookahead_samples: int = 0):
    """``actor:random`` = the STAGE actor with the training architecture and random weights
    (same compute as a trained one); anything else goes through the planner's loader (with its
    ``lookahead_samples`` parameter)."""
    if spec == 'actor:random':
        import torch
        from stage_planner.learning.learned_policy import LearnedPolicy
        from stage_planner.core.observation import MapStatic
        from stage_planner.learning.train import build_models
        from stage_planner.learning.train_config import TrainConfig
        torch.manual_seed(0)
        static = MapStatic.from_topo(topo)
        actor, _ = build_models(TrainConfig(), static)
        return LearnedPolicy(actor, static)
    from stage_planner.runtime.planner_config import load_policy_spec
    return load_policy_spec(spec, topo, lookahead_samples)


def bench_pure(a, topo) -> dict:
    from loopback import Loopback
    from sim_bridge.sim_core import SimConfig, SimScenario
    from stage_planner.runtime.parameters import PlannerConfig
    from stage_planner.runtime.planner_core import SendGoal
    policy = make_policy(a.policy, topo, a.lookahead_samples)
    lat, episodes, states = [], 0, []
    cfg = PlannerConfig(robot='x', startup_wait_s=0.0, timing=a.timing, nav_timeout_s=1e6, teammate_timeout_s=1e6)
    while len(lat) < a.decisions and episodes < a.max_episodes:
        lb = Loopback(topo, policy, SimScenario(seed=episodes), planner_cfg=cfg, sim_cfg=SimConfig(speed=4.0))
        for core in lb.cores.values():
            orig = core.on_odom

            def timed(x, y, yaw, now, _orig=orig):
                t0 = time.perf_counter()
                out = _orig(x, y, yaw, now)
                if any(isinstance(c, SendGoal) for c in out):
                    lat.append((time.perf_counter() - t0) * 1e3)
                return out
            core.on_odom = timed
        states.append(lb.run(3600.0))
        episodes += 1
    return {'latencies': lat, 'episodes': episodes, 'mission_states': {s: states.count(s) for s in set(states)}}


def bench_dds(a, topo) -> dict:
    from stage_planner.bringup import supervisor as bringup
    from stage_planner.bringup.nodes_spec import BringupConfig
    lat, cpu, states = [], [], []
    root = a.out or tempfile.mkdtemp(prefix='bench_latency_')
    policy = a.policy
    if policy == 'actor:random':      # the planner nodes load checkpoints: save the random actor as one
        from stage_planner.learning.checkpoint import save_policy
        from stage_planner.learning.train_config import TrainConfig
        os.makedirs(root, exist_ok=True)
        policy = os.path.join(root, 'random_actor.pt')
        save_policy(policy, make_policy('actor:random', topo).actor, topo, TrainConfig())
    for ep in range(a.episodes):
        out = os.path.join(root, f'ep{ep}')
        cfg = BringupConfig(map=a.map, policy=policy, num_robots=a.num_robots or 0, seed=ep, timing=a.timing,
                            time_scale=a.time_scale, out_dir=out, with_map_server=False)
        res = bringup.run(cfg, timeout=a.timeout, quiet=True, linger_s=0.3)
        states.append(res['state'])
        for f in glob.glob(os.path.join(out, 'logs', '*stage_planner.log')):
            for line in open(f, encoding='utf-8'):
                m = re.search(r'decision latency ([0-9.]+) ms .*cpu ([0-9.]+) ms', line)
                if m:
                    lat.append(float(m.group(1)))
                    cpu.append(float(m.group(2)))
    c = np.asarray(cpu)
    return {'latencies': lat, 'episodes': a.episodes,
            'cpu_median_ms': round(float(np.median(c)), 3) if len(c) else None,
            'cpu_p99_ms': round(float(np.percentile(c, 99)), 3) if len(c) else None, 'mission_states': {s: states.count(s) for s in set(states)},
            'out': root}


def main(argv=None) -> int:
    from topo_map.loader import MapError, ScenarioOverrides, load_map
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--map', default='office')
    ap.add_argument('--num-robots', type=int, default=4)
    ap.add_argument('--policy', default='actor:random',
                    help="actor:random (STAGE actor, random weights), baseline:<name> or a checkpoint")
    ap.add_argument('--lookahead-samples', type=int, default=0,
                    help="pure mode: the planner's lookahead_samples parameter (0: off); not with actor:random")
    ap.add_argument('--timing', default='async', choices=('async', 'lockstep'))
    ap.add_argument('--mode', default='pure', choices=('pure', 'dds'))
    ap.add_argument('--decisions', type=int, default=400, help='pure mode: at least this many decisions')
    ap.add_argument('--max-episodes', type=int, default=200)
    ap.add_argument('--episodes', type=int, default=2, help='dds mode: missions to run')
    ap.add_argument('--time-scale', type=float, default=10.0, help='dds mode')
    ap.add_argument('--timeout', type=float, default=240.0, help='dds mode: wall seconds per mission')
    ap.add_argument('--out', default='', help='dds mode: output dir')
    a = ap.parse_args(argv)
    if a.num_robots < 1 or a.decisions < 1 or a.lookahead_samples < 0:
        print('bench_decision_latency: error: --num-robots and --decisions must be >= 1, --lookahead-samples >= 0',
              file=sys.stderr)
        return 2
    if a.lookahead_samples and (a.policy == 'actor:random' or a.mode != 'pure'):
        print('bench_decision_latency: error: --lookahead-samples needs --mode pure and a checkpoint or '
              'baseline:<name> policy', file=sys.stderr)
        return 2
    try:
        topo = load_map(a.map, ScenarioOverrides(num_robots=a.num_robots))
    except MapError as e:
        print(f'bench_decision_latency: error: {e}', file=sys.stderr)
        return 2
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:
        pass
    t0 = time.time()
    r = bench_pure(a, topo) if a.mode == 'pure' else bench_dds(a, topo)
    d = np.asarray(r.pop('latencies'))
    out = {'what': 'decision latency: odometry completing an arrival -> next goal_pose published',
           'mode': a.mode, 'map': a.map, 'num_robots': len(topo.robot_names), 'policy': a.policy,
           'lookahead_samples': a.lookahead_samples,
           'timing': a.timing, 'decisions': int(len(d)),
           'median_ms': round(float(np.median(d)), 3) if len(d) else None,
           'p99_ms': round(float(np.percentile(d, 99)), 3) if len(d) else None,
           'max_ms': round(float(d.max()), 3) if len(d) else None,
           'target_median_ms': 10.0, 'wall_s': round(time.time() - t0, 1), **r,
           'machine': machine(), 'command': ' '.join([os.path.basename(sys.argv[0])] + (argv or sys.argv[1:]))}
    print(json.dumps(out, indent=1))
    return 0 if len(d) else 1


if __name__ == '__main__':
    sys.exit(main())
