"""STAGE wire contract over standard interfaces (see :mod:`stage_msgs_py.codec` for why JSON on
``std_msgs/String``).

Pure modules (no rclpy): :mod:`.codec` (dataclasses, to_json/from_json, check_against_map),
:mod:`.topics` (names). ROS adapters: :mod:`.qos` (profiles), :mod:`.ros` (encode/decode,
typed publishers/subscriptions). Depends on no other STAGE package (the ``stage-report-edge``
CLI, which validates against a map, is :mod:`topo_map.report_edge`).
"""
from .codec import (EDGE_SOURCES, EDGE_STATUSES, KINDS, MISSION_STATES, ROBOT_MODES, SCHEMA_VERSION,
                    EdgeStatus, MessageError, MissionStatus, RobotState, TargetFound, check_against_map,
                    from_json, to_json)

__all__ = ['EDGE_SOURCES', 'EDGE_STATUSES', 'KINDS', 'MISSION_STATES', 'ROBOT_MODES', 'SCHEMA_VERSION',
           'EdgeStatus', 'MessageError', 'MissionStatus', 'RobotState', 'TargetFound', 'check_against_map',
           'from_json', 'to_json']
