"""``topo-map-server``: serves a STAGE map on ROS 2 and draws the team state in RViz.

Node ``map_server``. Publishes the map YAML (canonical, after overrides) once on ``/stage/map``
(transient local: late joiners get it), listens to ``/stage/edge_status``, ``/stage/robot_state``,
``/stage/target_found`` and ``/stage/mission_status`` (each payload validated by stage_msgs_py
and against the map; a reject logs a throttled warning and changes nothing), and publishes a ``MarkerArray`` on
``/stage/markers`` at ``publish_rate_hz`` (content: :mod:`topo_map.markers`).

Parameters (:class:`MapServerConfig`; defaults from ``config/map_server.yaml``, overridable with
``--ros-args -p name:=value`` or ``--ros-args --params-file FILE``)::

    python -m topo_map.map_server_node --ros-args -p map:=simple_case

A bad map or parameter prints ONE line on stderr and exits 2.
"""
from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass
from typing import List, Optional

import rclpy
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from stage_msgs_py.codec import MISSION_RE
from stage_msgs_py import topics
from stage_msgs_py.node_runner import bad_ros_args, fail
from stage_msgs_py.qos import map_qos, markers_qos
from stage_msgs_py.ros import make_subscription, stopped_meanwhile
from topo_map.loader import MapError, ScenarioOverrides, dump_map, load_map, overrides_from_params
from topo_map.markers import MapView, build_markers
from topo_map.share import share_path

NODE_NAME = 'map_server'


@dataclass(frozen=True)
class MapServerConfig:
    """Map server parameters (ROS parameters of the same names)."""

    map: str = 'simple_case'          # shipped map name or path to a map YAML
    publish_rate_hz: float = 2.0      # MarkerArray publish rate (> 0)
    frame_id: str = ''                # override the map's frame_id ('' = as in the map)
    num_robots: int = 0               # scenario override: team size (0 = as in the map)
    passable_prob: float = -1.0       # scenario override: prior passability of every vulnerable edge (< 0 = as in the map)
    horizon: int = 0                  # scenario override: horizon (0 = as in the map)
    mission_id: str = ''              # show only this mission's messages ('' = every message)

    def validate(self) -> 'MapServerConfig':
        if not self.map:
            raise ValueError("parameter 'map' is empty: give a shipped map name or a path")
        if not self.publish_rate_hz > 0 or self.publish_rate_hz > 100:
            raise ValueError(f"parameter 'publish_rate_hz' must be in (0, 100], got {self.publish_rate_hz}")
        if self.num_robots < 0:
            raise ValueError(f"parameter 'num_robots' must be >= 0, got {self.num_robots}")
        if self.horizon < 0:
            raise ValueError(f"parameter 'horizon' must be >= 0, got {self.horizon}")
        if self.passable_prob > 1.0:
            raise ValueError(f"parameter 'passable_prob' must be <= 1 (< 0 = as in the map), got {self.passable_prob}")
        if not MISSION_RE.match(self.mission_id):
            raise ValueError(f"parameter 'mission_id' must be at most 64 characters of [A-Za-z0-9_.:-], "
                             f"got {self.mission_id!r}")
        return self

    def overrides(self) -> ScenarioOverrides:
        return overrides_from_params(self.passable_prob, self.num_robots, self.horizon)


class ConfigError(ValueError):
    """A bad parameter (one line)."""


def default_params_file() -> Optional[str]:
    """``share/topo_map/config/map_server.yaml`` if installed, else the source tree copy."""
    path = share_path('topo_map', 'config', 'map_server.yaml') or os.path.normpath(
        os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'config', 'map_server.yaml'))
    return path if os.path.isfile(path) else None


def read_config(node: Node) -> MapServerConfig:
    """Declare every :class:`MapServerConfig` field as a parameter and read it. Raises ConfigError."""
    values = {}
    for f in dataclasses.fields(MapServerConfig):
        try:
            # dynamic typing so that '-p publish_rate_hz:=5' (an integer) is accepted; types checked below
            node.declare_parameter(f.name, f.default, ParameterDescriptor(dynamic_typing=True))
            v = node.get_parameter(f.name).value
        except Exception as e:  # noqa: BLE001 -- rclpy raises several types for a badly typed override
            raise ConfigError(f"parameter '{f.name}': {str(e).splitlines()[0] if str(e) else type(e).__name__} "
                              f'(expected {type(f.default).__name__})') from None
        if isinstance(f.default, float) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if type(v) is not type(f.default):
            raise ConfigError(f"parameter '{f.name}' must be {type(f.default).__name__}, got {v!r}")
        values[f.name] = v
    try:
        return MapServerConfig(**values).validate()
    except ValueError as e:
        raise ConfigError(str(e)) from None


def _color(c) -> ColorRGBA:
    return ColorRGBA(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=float(c[3]))


def to_marker(d: dict, frame_id: str, stamp) -> Marker:
    """One :mod:`topo_map.markers` dict -> ``visualization_msgs/Marker``."""
    m = Marker()
    m.header.frame_id = frame_id
    m.header.stamp = stamp
    m.ns, m.id = d['ns'], int(d['id'])
    m.type = getattr(Marker, d['type'])
    m.action = getattr(Marker, d['action'])
    x, y, z = d.get('pose', (0.0, 0.0, 0.0))
    m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), float(z)
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in d.get('scale', (1.0, 1.0, 1.0)))
    m.color = _color(d.get('color', (1.0, 1.0, 1.0, 1.0)))
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in d.get('points', [])]
    m.colors = [_color(c) for c in d.get('colors', [])]
    m.text = d.get('text', '')
    m.lifetime = Duration()          # 0 = forever: we republish the full set anyway
    m.frame_locked = False
    return m


class MapServer(Node):
    """Reads its :class:`MapServerConfig` parameters, loads the map and starts serving it on
    construction (a bad parameter or map raises one of ``START_ERRORS``, one line, before any log
    line). ``node_kwargs`` go to ``rclpy.node.Node`` (e.g. ``cli_args``)."""

    PROG = 'topo-map-server'
    START_ERRORS = (ConfigError, MapError)

    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        self.cfg = read_config(self)        # ConfigError on a bad parameter
        self.topo = None
        self.view: Optional[MapView] = None
        self.published = 0
        topo = self.load()                  # MapError: a bad map prints exactly one line
        log = self.get_logger()
        log.info(f'config: {self.cfg}')
        self.serve(topo)
        log.info(f'serving map {topo.name!r} ({topo.num_nodes} nodes, {len(topo.edges)} edges, '
                 f'{len(topo.vulnerable)} vulnerable) from {topo.source} on {topics.MAP}; '
                 f'markers on {topics.MARKERS} at {self.cfg.publish_rate_hz} Hz, frame {topo.frame_id!r}')

    def load(self):
        """The configured map with the scenario overrides and frame override applied (MapError)."""
        topo = load_map(self.cfg.map, self.cfg.overrides())
        if self.cfg.frame_id:
            topo = dataclasses.replace(topo, frame_id=self.cfg.frame_id, _index={})
        return topo

    def serve(self, topo) -> None:
        self.topo = topo
        self.frame_id = topo.frame_id
        self.view = MapView(topo)
        self.map_text = dump_map(topo, header=f'# served by {NODE_NAME} from {topo.source}\n')
        self.map_pub = self.create_publisher(String, topics.MAP, map_qos())
        self.map_pub.publish(String(data=self.map_text))
        self.marker_pub = self.create_publisher(MarkerArray, topics.MARKERS, markers_qos())
        self.subs = [
            make_subscription(self, 'edge_status', self._changed(self.view.apply_edge_status), topo=topo,
                              mission=self.cfg.mission_id),
            make_subscription(self, 'robot_state', self._changed(self.view.apply_robot_state), topo=topo,
                              mission=self.cfg.mission_id),
            make_subscription(self, 'target_found', self._changed(self.view.apply_target_found), topo=topo,
                              mission=self.cfg.mission_id),
            make_subscription(self, 'mission_status', self._changed(self.view.apply_mission_status), topo=topo,
                              mission=self.cfg.mission_id),
        ]
        self.timer = self.create_timer(1.0 / self.cfg.publish_rate_hz, self.publish_markers)
        self.publish_markers()

    def _changed(self, apply):
        def cb(msg):
            apply(msg)
            self.get_logger().info(f'{msg.KIND}: {msg}', throttle_duration_sec=1.0)
        return cb

    def set_belief(self, belief) -> None:
        """Hook for a future broadcast target belief (``[n]`` over dense node indices)."""
        self.view.set_belief(belief)

    def marker_array(self) -> MarkerArray:
        stamp = self.get_clock().now().to_msg()
        return MarkerArray(markers=[to_marker(d, self.frame_id, stamp) for d in build_markers(self.view)])

    def publish_markers(self) -> None:
        self.marker_pub.publish(self.marker_array())
        self.published += 1


def default_ros_args() -> List[str]:
    """The shipped YAML as the first params file: any --params-file / -p given later wins."""
    defaults = default_params_file()
    return ['--ros-args', '--params-file', defaults] if defaults else []


def main(args: Optional[List[str]] = None) -> int:
    """``topo-map-server`` (``args``: the command line, default ``sys.argv``); returns the exit code."""
    argv = list(sys.argv if args is None else args)
    try:
        rclpy.init(args=argv[:1] + default_ros_args() + argv[1:])
    except Exception as e:  # noqa: BLE001 -- e.g. a malformed --ros-args or params file
        return fail(MapServer.PROG, bad_ros_args(e))
    node = None
    try:
        node = MapServer()
        rclpy.spin(node)
    except MapServer.START_ERRORS as e:
        return fail(MapServer.PROG, str(e))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if not stopped_meanwhile():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
