"""How a planner's chosen node reaches the robot's navigation stack.

:class:`GoalBackend` is the interface; :class:`PoseTopicBackend` (default, 'pose_topic') hands a
:class:`PoseGoal` to a publish function that the node binds to ``/<robot>/goal_pose``
(geometry_msgs/PoseStamped, frame ``map``). The Nav2 ``NavigateToPose`` action client
(``goal_backend: navigate_to_pose``) implements the same interface in :mod:`.planner_node`, where
rclpy lives; it needs nav2_msgs.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional


@dataclass(frozen=True)
class PoseGoal:
    """A navigation goal: node ``node_id`` at (x, y) metres in ``frame_id``, heading ``yaw`` rad."""

    node_id: int
    x: float
    y: float
    yaw: float
    frame_id: str = 'map'
    step: int = 0          # the team step this goal is for


class GoalBackend:
    """Interface: send a goal (replacing any previous one) and cancel it."""

    name = 'abstract'

    def send(self, goal: PoseGoal) -> None:
        raise NotImplementedError

    def cancel(self) -> None:
        """Stop pursuing the current goal (used when the mission ends)."""


class PoseTopicBackend(GoalBackend):
    """Publishes each goal as a PoseStamped through ``publish(goal)`` (bound by the node)."""

    name = 'pose_topic'

    def __init__(self, publish: Callable[[PoseGoal], None]):
        self._publish = publish
        self.last: Optional[PoseGoal] = None

    def send(self, goal: PoseGoal) -> None:
        self.last = goal
        self._publish(goal)

    def cancel(self) -> None:
        self.last = None   # a pose topic has no cancel: the robot holds at its last goal


def make_backend(name: str, publish: Callable[[PoseGoal], None]) -> GoalBackend:
    if name == 'pose_topic':
        return PoseTopicBackend(publish)
    raise ValueError(f'unknown goal backend {name!r}')
