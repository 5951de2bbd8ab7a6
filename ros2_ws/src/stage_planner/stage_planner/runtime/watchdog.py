"""Navigation watchdog (pure): detects a robot that makes no progress toward its goal.

No progress (distance to the goal not reduced by ``epsilon``) for ``timeout_s`` -> RESEND the goal
once; still none for another ``timeout_s`` -> BLOCKED (the planner reports the edge being traversed
as blocked, source 'watchdog', and decides again from the previous node).
"""
from __future__ import annotations

import enum
import math

class WatchdogVerdict(enum.Enum):
    OK = 'ok'
    RESEND = 'resend'
    BLOCKED = 'blocked'


class NavWatchdog:
    def __init__(self, timeout_s: float, epsilon: float = 0.05):
        self.timeout_s = float(timeout_s)
        self.epsilon = float(epsilon)
        self.active = False
        self.best = math.inf          # smallest distance to the goal seen since the last progress
        self.since = 0.0              # time of the last progress (or of start / resend)
        self.resent = False

    def start(self, now: float, distance: float = math.inf) -> None:
        """A new goal was sent at ``now`` with the robot ``distance`` metres away."""
        self.active, self.best, self.since, self.resent = True, distance, now, False

    def stop(self) -> None:
        self.active = False

    def progress(self, now: float, distance: float) -> None:
        """Feed the current distance to the goal (from odometry)."""
        if not self.active or not math.isfinite(distance):
            return
        if distance < self.best - self.epsilon or not math.isfinite(self.best):
            self.best, self.since = distance, now

    def check(self, now: float) -> WatchdogVerdict:
        """RESEND once, then BLOCKED (after which the watchdog is inactive until the next start)."""
        if not self.active or now - self.since < self.timeout_s:
            return WatchdogVerdict.OK
        if not self.resent:
            self.resent, self.since = True, now
            return WatchdogVerdict.RESEND
        self.active = False
        return WatchdogVerdict.BLOCKED
