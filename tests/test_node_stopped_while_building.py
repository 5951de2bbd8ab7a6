"""A node stopped (SIGTERM: rclpy shuts its context down) while its constructor still runs: the
constructor's rclpy calls fail on the dead context, and main() ends quietly instead of with a
traceback. Any other constructor failure, with the context alive, is still raised."""
import importlib

import pytest

pytestmark = pytest.mark.ros

MAINS = [('sim_bridge.sim_node', 'SimNode', ['sim_bridge']),
         ('stage_planner.ros.planner_node', 'PlannerNode', ['stage_planner', '--ros-args', '-p', 'robot:=robot1']),
         ('topo_map.map_server_node', 'MapServer', ['map_server']),
         ('sim_bridge.mission_watch_node', 'MissionWatch', ['mission_watch'])]


def _patched(monkeypatch, module, cls, shut_down_first):
    import rclpy
    mod = importlib.import_module(module)
    base = getattr(mod, cls)

    class Stopped(base):
        def __init__(self, *a, **kw):
            if shut_down_first:
                rclpy.shutdown()          # what the SIGTERM handler does mid-construction
            raise RuntimeError('Failed to create publisher: rcl node\'s context is invalid')
    monkeypatch.setattr(mod, cls, Stopped)
    return mod


@pytest.mark.parametrize('module, cls, argv', MAINS)
def test_stopped_while_building_ends_quietly(ros_env, monkeypatch, module, cls, argv):
    mod = _patched(monkeypatch, module, cls, shut_down_first=True)
    assert mod.main(argv) in (0, 1)     # mission_watch: 1 = stopped before the mission ended


@pytest.mark.parametrize('module, cls, argv', MAINS[:2])
def test_a_constructor_fault_with_the_context_alive_is_raised(ros_env, monkeypatch, module, cls, argv):
    mod = _patched(monkeypatch, module, cls, shut_down_first=False)
    with pytest.raises(RuntimeError, match='context is invalid'):
        mod.main(argv)


def test_a_second_sigint_during_the_planners_last_words_does_not_cut_them(ros_env, monkeypatch):
    """A stopped planner (first SIGINT) hit by another SIGINT while it says its last words (a
    supervisor's stop meeting the node's own exit): last words and destruction both complete, main()
    returns 0 without a KeyboardInterrupt, and the SIGINT handler before main() is back afterwards."""
    import os
    import signal
    import time

    import rclpy
    mod = importlib.import_module('stage_planner.ros.planner_node')
    done = []

    class Stopping:
        START_ERRORS, PROG, finalized = mod.PlannerNode.START_ERRORS, mod.PlannerNode.PROG, False

        def last_words(self):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)                  # the signal is delivered inside the last words
            done.append('last_words')

        def destroy_node(self):
            done.append('destroy_node')

    def first_sigint(*_a, **_kw):
        raise KeyboardInterrupt
    monkeypatch.setattr(mod, 'PlannerNode', Stopping)
    monkeypatch.setattr(rclpy, 'spin_once', first_sigint)
    before = signal.getsignal(signal.SIGINT)
    try:
        assert mod.main(['stage_planner']) == 0
        assert done == ['last_words', 'destroy_node']
        # main()'s own handler (interrupt_on_sigint's), restored after the last words
        assert getattr(signal.getsignal(signal.SIGINT), '__qualname__', '') == 'interrupt_on_sigint.<locals>.handler'
    finally:
        signal.signal(signal.SIGINT, before)
