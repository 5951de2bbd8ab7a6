"""Navigation watchdog: resend once, then blocked; progress resets the timer."""
from stage_planner.runtime.watchdog import NavWatchdog, WatchdogVerdict as V


def test_no_progress_resend_then_blocked():
    w = NavWatchdog(timeout_s=2.0, epsilon=0.05)
    w.start(0.0, 5.0)
    assert w.check(1.9) == V.OK
    assert w.check(2.0) == V.RESEND
    assert w.check(3.9) == V.OK          # timer restarted at the resend
    assert w.check(4.0) == V.BLOCKED
    assert w.check(10.0) == V.OK         # inactive after BLOCKED
    assert not w.active


def test_progress_resets_timer():
    w = NavWatchdog(timeout_s=2.0, epsilon=0.05)
    w.start(0.0, 5.0)
    for k in range(1, 40):
        w.progress(0.5 * k, 5.0 - 0.1 * k)
        assert w.check(0.5 * k) == V.OK


def test_jitter_below_epsilon_is_not_progress():
    w = NavWatchdog(timeout_s=1.0, epsilon=0.05)
    w.start(0.0, 5.0)
    w.progress(0.5, 4.98)
    w.progress(0.9, 4.97)
    assert w.check(1.0) == V.RESEND


def test_stop_and_inactive():
    w = NavWatchdog(timeout_s=1.0)
    assert w.check(100.0) == V.OK
    w.start(0.0, 1.0)
    w.stop()
    assert w.check(5.0) == V.OK
