"""THE node list of a STAGE deployment: one function used by ``stage-bringup`` (subprocesses) and by
``launch/stage_sim.launch.py`` / ``launch/stage_robot.launch.py`` (launch_ros), so both start the
same nodes with the same parameters. Pure: imports neither rclpy nor launch.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Dict, List, Tuple

from stage_planner.runtime.parameters import DEFAULTS as PLANNER_DEFAULTS

SPEED_MARGIN = 2.0               # the planners' max_speed over the simulated robots' speed
PLANNER_MODULE = 'stage_planner.ros.planner_node'
SIM_MODULE = 'sim_bridge.sim_node'
MAP_SERVER_MODULE = 'topo_map.map_server_node'


@dataclass(frozen=True)
class NodeSpec:
    """One node: how launch_ros starts it (package, executable) and how bringup does (module)."""

    name: str                         # ROS node name
    package: str
    executable: str                   # console script installed in lib/<package>
    module: str                       # ``python -m <module>``
    namespace: str                    # '' or '/<robot>'
    parameters: Tuple[Tuple[str, Any], ...]   # (name, value), sorted by name

    @property
    def params(self) -> Dict[str, Any]:
        return dict(self.parameters)

    @property
    def label(self) -> str:
        return f'{self.namespace.strip("/")}/{self.name}' if self.namespace else self.name


@dataclass(frozen=True)
class BringupConfig:
    """A simulated (or real) STAGE team. Times in seconds; see ``stage-bringup --help``."""

    map: str = PLANNER_DEFAULTS['map']        # shipped map name or path
    policy: str = PLANNER_DEFAULTS['policy']  # checkpoint path or baseline:<name>, for every planner
    scenario: str = ''                # sim scenario YAML ('' = drawn from the priors)
    seed: int = -1                    # sim episode seed (-1 = the scenario's)
    time_scale: float = 1.0           # sim clock / wall clock (every node but the sim runs on the sim clock)
    speed: float = 1.0                # simulated robot speed, m/s
    # scenario overrides, the same for every node (topo_map.loader.override_params)
    passable_prob: float = PLANNER_DEFAULTS['passable_prob']   # prior passability of every vulnerable edge (< 0 = as in the map)
    num_robots: int = PLANNER_DEFAULTS['num_robots']   # team size override (0 = as in the map)
    horizon: int = PLANNER_DEFAULTS['horizon']   # horizon override (0 = as in the map)
    timing: str = PLANNER_DEFAULTS['timing']  # planner timing
    out_dir: str = ''                 # episode log, bag, planner state files ('' = none)
    robots: Tuple[str, ...] = ()      # planners to start ('' = every robot of the map's scenario)
    with_sim: bool = True             # start sim_bridge
    with_map_server: bool = True      # start topo_map's map server
    planner_params: Tuple[Tuple[str, Any], ...] = ()   # extra planner parameters (override the derived ones)
    sim_params: Tuple[Tuple[str, Any], ...] = ()       # extra sim parameters
    mission_id: str = ''              # every node's mission_id ('' = unscoped); stage-bringup makes one per mission
    manage_lifecycle: bool = False    # planners start unconfigured (autostart false); the bringup configures and activates them


def team_names(cfg: BringupConfig) -> List[str]:
    """Robot names of the scenario (after the team-size override). Raises MapError."""
    from topo_map.loader import load_map
    ov = scenario_overrides(cfg)
    return load_map(cfg.map, ov if ov.any() else None).robot_names


def scenario_overrides(cfg: BringupConfig):
    """The config's scenario overrides (``topo_map.loader.ScenarioOverrides``)."""
    from topo_map.loader import overrides_from_params
    return overrides_from_params(cfg.passable_prob, cfg.num_robots, cfg.horizon)


def _override_params(cfg: BringupConfig) -> Dict[str, Any]:
    from topo_map.loader import override_params
    return override_params(scenario_overrides(cfg))


def node_list(cfg: BringupConfig) -> List[NodeSpec]:
    """Map server, one planner per robot (namespace /<robot>), sim bridge -- in start order.

    With the sim, every other node runs on its ``/clock`` (``use_sim_time: true``): the planners'
    timeouts are the seconds of ``config/planner.yaml`` in simulated time at any ``time_scale``, and
    their ``max_speed`` is :data:`SPEED_MARGIN` x the simulated speed."""
    robots = list(cfg.robots) or team_names(cfg)
    common = {'use_sim_time': True} if cfg.with_sim else {}     # every node but the sim
    if cfg.mission_id:
        common['mission_id'] = cfg.mission_id
    out: List[NodeSpec] = []
    if cfg.with_map_server:
        out.append(NodeSpec('map_server', 'topo_map', 'topo-map-server', MAP_SERVER_MODULE, '',
                            _sorted({'map': cfg.map, **_override_params(cfg), **common})))
    for r in robots:
        p = {'robot': r, 'map': cfg.map, 'policy': cfg.policy, **_override_params(cfg), 'timing': cfg.timing,
             **common}
        if cfg.with_sim:
            p['max_speed'] = round(SPEED_MARGIN * cfg.speed, 3)
        if cfg.out_dir:
            p['state_file'] = os.path.join(cfg.out_dir, 'state', f'{r}.json')
        if cfg.manage_lifecycle:
            p['autostart'] = False
        p.update(dict(cfg.planner_params))
        out.append(NodeSpec('stage_planner', 'stage_planner', 'stage-planner', PLANNER_MODULE,
                            f'/{r}', _sorted(p)))
    if cfg.with_sim:
        p = {'map': cfg.map, 'scenario': cfg.scenario, 'seed': cfg.seed, 'time_scale': float(cfg.time_scale),
             'speed': float(cfg.speed), **_override_params(cfg), 'out_dir': cfg.out_dir,
             'robot_timeout_s': PLANNER_DEFAULTS['teammate_timeout_s']}
        if cfg.mission_id:
            p['mission_id'] = cfg.mission_id
        p.update(dict(cfg.sim_params))
        out.append(NodeSpec('sim_bridge', 'sim_bridge', 'sim-bridge', SIM_MODULE, '', _sorted(p)))
    return out


def _sorted(d: Dict[str, Any]) -> Tuple[Tuple[str, Any], ...]:
    return tuple(sorted(d.items()))


def params_yaml(spec: NodeSpec) -> str:
    """A ``--params-file`` document for one node (``/**`` so namespace and name do not matter)."""
    import yaml
    return yaml.safe_dump({'/**': {'ros__parameters': spec.params}}, sort_keys=True)


def ros_args(spec: NodeSpec, params_file: str) -> List[str]:
    """``--ros-args -r __node:=name [-r __ns:=/robot] [--params-file FILE]``: a node's process arguments,
    or its ``cli_args`` when it shares a process with others (composed bringup)."""
    args = ['--ros-args', '-r', f'__node:={spec.name}']
    if spec.namespace:
        args += ['-r', f'__ns:={spec.namespace}']
    return args + (['--params-file', params_file] if params_file else [])


NODE_RUNNER = 'stage_msgs_py.node_runner'   # runs a node module's main(), see run_node_module


def command(spec: NodeSpec, params_file: str, python: str) -> List[str]:
    """``python -m stage_msgs_py.node_runner module --ros-args -r __node:=name [-r __ns:=/robot]
    --params-file FILE``: ``python -m module ...``, quiet when stopped while still importing."""
    return [python, '-m', NODE_RUNNER, spec.module] + ros_args(spec, params_file)


def launch_description(arguments: Dict[str, str], specs_for):
    """The ``LaunchDescription`` of a launch file: one DeclareLaunchArgument per entry of
    ``arguments`` (name -> default string) and the nodes ``specs_for(argument strings)`` returns.

    ``launch`` / ``launch_ros`` are imported here, only when a launch file is really launched:
    they are not on PyPI, and the tests check the node lists without them."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    def setup(context):
        args = {k: LaunchConfiguration(k).perform(context) for k in arguments}
        return [Node(package=s.package, executable=s.executable, name=s.name, namespace=s.namespace or None,
                     parameters=[s.params], output='screen') for s in specs_for(args)]

    return LaunchDescription([DeclareLaunchArgument(k, default_value=v) for k, v in arguments.items()]
                             + [OpaqueFunction(function=setup)])
