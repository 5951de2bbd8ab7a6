"""One ``stage-bringup`` mission, whatever hosts its nodes: the command line (:func:`parse_args`,
:func:`check_args`, :func:`config_from_args`), the output dir and params files (:func:`prepare`),
the mission-watch helper node (:data:`WATCH`), the result dict both runners return
(:func:`new_result`, :func:`finish_result`) and the run with its summary line (:func:`run_mission`).

Both runners import only this module and :mod:`stage_planner.bringup.nodes_spec`:
:func:`stage_planner.bringup.supervisor.run` (one process per node) and
:func:`stage_planner.bringup.composed_bringup.run` (every node in one process);
:mod:`stage_planner.bringup.cli` (``stage-bringup``) picks one. Imports no rclpy.
"""
from __future__ import annotations

import argparse
import os
import re
import secrets
import sys
import tempfile
from typing import Any, Callable, Dict, List, Optional, Tuple

from sim_bridge.sim_core import ScenarioError, load_scenario
from stage_msgs_py.codec import MISSION_RE
from topo_map.loader import MapError, add_override_args, load_map, override_params, overrides_from_args

from stage_planner.bringup.nodes_spec import BringupConfig, NodeSpec, node_list, params_yaml
from stage_planner.core.policy import BASELINE_PREFIX
from stage_planner.core.resources import PolicyNotFound, checkpoint_path
from stage_planner.runtime.parameters import TIMINGS

PROG = 'stage-bringup'
DESCRIPTION = ('start a simulated STAGE team (map server, one planner per robot, sim bridge), wait for the end '
               'of the mission, stop every node')
EXIT_CAPTURED, EXIT_FAILED, EXIT_BAD_ARGS, EXIT_INTERRUPTED = 0, 1, 2, 130
DEFAULT_RESTARTS = 3     # per planner: a crash loop still ends the mission soon

# the helper node that reports the end of the mission (the first MissionStatus that is not 'running')
WATCH = NodeSpec('mission_watch', 'sim_bridge', '', 'sim_bridge.mission_watch_node', '', ())


def watch_args(cfg: BringupConfig) -> List[str]:
    """The mission watch's ROS arguments: it ends the mission on a status of this mission only."""
    return ['--ros-args', '-p', f'mission_id:={cfg.mission_id}'] if cfg.mission_id else []

Result = Dict[str, Any]
Runner = Callable[[BringupConfig, float], Result]     # run(cfg, timeout) of either runner


class _Parser(argparse.ArgumentParser):
    def error(self, message):   # one stderr line, exit 2 (argparse would add the usage)
        print(f'{self.prog}: error: {message}', file=sys.stderr)
        sys.exit(EXIT_BAD_ARGS)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog=PROG, description=DESCRIPTION)
    ap.add_argument('--map', default=BringupConfig.map, help=f'shipped map name or path (default {BringupConfig.map})')
    ap.add_argument('--policy', default=BringupConfig.policy,
                    help=f'checkpoint path, shipped policy name (lab_demo/seed0) or baseline:<name> '
                         f'(default {BringupConfig.policy})')
    ap.add_argument('--scenario', default='', help='sim scenario YAML (default: drawn from the priors)')
    ap.add_argument('--seed', type=int, default=-1, help='episode seed (default: the scenario\'s)')
    ap.add_argument('--time-scale', type=float, default=1.0, help='sim seconds per wall second (default 1)')
    ap.add_argument('--speed', type=float, default=1.0, help='robot speed in m/s (default 1)')
    ap.add_argument('--timing', default=BringupConfig.timing, choices=TIMINGS)
    ap.add_argument('--out', default='', help='output dir: episode.jsonl, bag/, logs (default: a temp dir)')
    ap.add_argument('--timeout', type=float, default=300.0, help='wall seconds before giving up (default 300)')
    ap.add_argument('--no-map-server', action='store_true', help='do not start topo_map\'s map server')
    ap.add_argument('--in-process', action='store_true',
                    help='host every node in this one process (still over DDS) instead of one process each')
    ap.add_argument('--restarts', type=int, default=None, metavar='N',
                    help='restart a planner or map-server process that dies before the end of the mission up '
                         f'to N times each (a planner resumes from its state file; 0 = end the mission; default '
                         f'{DEFAULT_RESTARTS}; '
                         'not with --in-process, where a node cannot die alone)')
    ap.add_argument('--mission-id', default=None,
                    help='the mission id every node stamps on its messages and checks on those it receives '
                         '(default: MAP-<8 random hex digits>); a second mission on the same ROS domain is refused')
    ap.add_argument('--lifecycle', action='store_true',
                    help='managed start, as Nav2\'s lifecycle manager does it: planners start unconfigured '
                         '(autostart false) and the bringup configures and activates each one (a restarted one '
                         'too) through its lifecycle services before the sim clock starts')
    add_override_args(ap)   # passed to every node as its passable_prob / num_robots / horizon parameters
    return ap


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def check_args(a: argparse.Namespace) -> Optional[str]:
    """The one-line problem with the arguments, or None (nothing is written before this passes)."""
    if not a.time_scale > 0:
        return f'--time-scale must be > 0, got {a.time_scale}'
    if not a.speed > 0:
        return f'--speed must be > 0, got {a.speed}'
    if not a.timeout > 0:
        return f'--timeout must be > 0, got {a.timeout}'
    if a.restarts is not None and a.restarts < 0:
        return f'--restarts must be >= 0, got {a.restarts}'
    if a.restarts is not None and a.in_process:
        return '--restarts: not with --in-process (its nodes share one process and cannot be restarted alone)'
    if a.mission_id is not None and not (a.mission_id and MISSION_RE.match(a.mission_id)):
        return f'--mission-id: must be 1 to 64 characters of [A-Za-z0-9_.:-], got {a.mission_id!r}'
    if a.scenario and not os.path.isfile(a.scenario):
        return f'--scenario: no such file {a.scenario!r}'
    if not a.policy.startswith(BASELINE_PREFIX):
        try:
            checkpoint_path(a.policy)
        except PolicyNotFound as e:
            return f'--policy: {e}'
    try:
        topo = load_map(a.map, overrides_from_args(a))
    except MapError as e:
        return f'{e.entry}: {e.message}' if e.entry.startswith('--') else f'--map: {e}'
    try:   # the sim would refuse it at start-up, after the output dir is written
        load_scenario(a.scenario, topo)
    except ScenarioError as e:
        return f'--scenario: {e}'
    if not a.policy.startswith(BASELINE_PREFIX):
        # every planner would refuse a corrupt checkpoint, or one of another map, at start-up; torch
        # is imported (by the checkpoint loader) only here, for a checkpoint
        from stage_planner.registry import PolicySpecError, resolve
        try:
            resolve(a.policy, topo)
        except PolicySpecError as e:
            return f'--policy: {e}'
    return None


def usage_error(message: str) -> int:
    """``stage-bringup: error: message`` on stderr; returns the bad-arguments exit code."""
    print(f'{PROG}: error: {message}', file=sys.stderr)
    return EXIT_BAD_ARGS


def config_from_args(a: argparse.Namespace, out_dir: str) -> BringupConfig:
    return BringupConfig(map=a.map, policy=a.policy, scenario=os.path.abspath(a.scenario) if a.scenario else '',
                         seed=a.seed, time_scale=a.time_scale, speed=a.speed,
                         **override_params(overrides_from_args(a)),
                         timing=a.timing, out_dir=os.path.abspath(out_dir), with_map_server=not a.no_map_server,
                         mission_id=a.mission_id or new_mission_id(a.map), manage_lifecycle=a.lifecycle)


def new_mission_id(map_name: str) -> str:
    """``<map>-<8 hex digits>``: unique per mission (the map part is cut to the allowed characters)."""
    stem = re.sub(r'[^A-Za-z0-9_.-]', '_', os.path.splitext(os.path.basename(map_name))[0])[:40]
    return f'{stem}-{secrets.token_hex(4)}'


def prepare(cfg: BringupConfig) -> List[Tuple[NodeSpec, str]]:
    """The output dir, no stale planner state, one params file per node: ``[(spec, params file)]``
    in start order (both the process and the in-process bringup start from this)."""
    os.makedirs(cfg.out_dir, exist_ok=True)
    out = []
    for s in node_list(cfg):
        # a new mission: planners must not resume from an earlier run's records in a reused --out
        stale = s.params.get('state_file')
        if stale and os.path.isfile(stale):
            os.remove(stale)
        pfile = os.path.join(cfg.out_dir, 'params', f'{s.label.replace("/", "_")}.yaml')
        os.makedirs(os.path.dirname(pfile), exist_ok=True)
        with open(pfile, 'w', encoding='utf-8') as f:
            f.write(params_yaml(s))
        out.append((s, pfile))
    return out


def new_result() -> Result:
    """A mission result as both runners return it: ``state`` ('running' until the end; then
    captured / timeout / aborted from the sim, or wall_timeout, child_exited, node_failed,
    lifecycle_failed, interrupted), ``step`` (the end step, None if not seen), optionally ``failed`` (a node label),
    ``code`` (its exit code), ``exit_codes`` (label -> code); ``exit`` by :func:`finish_result`."""
    return {'state': 'running', 'step': None}


def finish_result(result: Result) -> Result:
    result['exit'] = EXIT_CAPTURED if result['state'] == 'captured' else EXIT_FAILED
    return result


def summary(res: Result, out_dir: str) -> str:
    msg = f'{PROG}: mission {res["state"]}'
    if res.get('step') is not None:
        msg += f' at step {res["step"]}'
    if res.get('failed') and 'code' in res:
        after = f' after {res["restarts_used"]} restarts' if res.get('restarts_used') else ''
        msg += f' ({res["failed"]} exited with code {res["code"]}{after}; see {out_dir}/logs)'
    elif res.get('failed') and res['state'] == 'lifecycle_failed':
        msg += f' ({res["failed"]} did not configure and activate: see its line above)'
    elif res.get('failed'):
        msg += f' ({res["failed"]} failed to start: see its line above)'
    return msg


def run_mission(a: argparse.Namespace, run: Runner) -> int:
    """One mission from checked arguments with ``run`` (either runner); prints where the output
    goes and the summary line; returns the process exit code (0 captured, 1 not, 130 interrupted)."""
    cfg = config_from_args(a, a.out or tempfile.mkdtemp(prefix='stage_bringup_'))
    print(f'{PROG}: {len(node_list(cfg))} nodes{" in one process" if a.in_process else ""}, '
          f'output in {cfg.out_dir}', flush=True)
    try:
        res = run(cfg, a.timeout)
    except KeyboardInterrupt:
        res = {'state': 'interrupted', 'exit': EXIT_FAILED}
    print(summary(res, cfg.out_dir), file=sys.stderr if res['exit'] else sys.stdout, flush=True)
    return EXIT_INTERRUPTED if res['state'] == 'interrupted' else res['exit']
