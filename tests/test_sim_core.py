"""Pure sim core: scenarios (and their one-line errors), straight-line motion that never crosses a
blocked edge, odometry noise, probes from ground truth, team steps with env semantics, bag writer."""
import math

import numpy as np
import pytest
from in_process import first_case_fast

from sim_bridge.sim_core import (ScenarioError, SimConfig, SimCore, SimScenario, load_scenario,
                                 scenario_from_dict, validate_config)
from stage_msgs_py.codec import RobotState
from topo_map.loader import load_map


@pytest.fixture(scope='module')
def topo():
    return load_map('simple_case')


def state(robot, node, step, alive=True):
    return RobotState(robot=robot, node=node, goal=node, step=step, mode='arrived', alive=alive, stamp=1.0)


def test_shipped_scenarios_load(topo):
    import glob
    import os
    files = sorted(glob.glob(os.path.join(os.path.dirname(__file__), '..', 'sim_bridge', 'config', 'simple_*.yaml')))
    assert len(files) >= 3
    for f in files:
        sc = load_scenario(f, topo)
        assert sc.target_start == topo.index(17)


@pytest.mark.parametrize('data,needle', [
    ([], 'must be a mapping'),
    ({'bogus': 1}, 'unknown scenario field'),
    ({'map': 'office'}, "not 'simple_case'"),
    ({'seed': -1}, 'seed must be'),
    ({'edges': [{'edge': [3, 16]}]}, 'edges[0] must be'),
    ({'edges': [{'edge': [3, 99], 'passable': True}]}, 'two node ids'),
    ({'edges': [{'edge': [1, 17], 'passable': True}]}, 'is not an edge'),
    ({'target_start': 99}, 'target_start'),
])
def test_bad_scenario_one_line(topo, data, needle):
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(data, topo, 'scn.yaml')
    assert needle in str(e.value) and '\n' not in str(e.value)


def test_missing_scenario_file(topo, tmp_path):
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(str(tmp_path / 'nope.yaml'), topo)
    (tmp_path / 'bad.yaml').write_text('a: [1,\n')
    with pytest.raises(ScenarioError, match='not valid YAML'):
        load_scenario(str(tmp_path / 'bad.yaml'), topo)


@pytest.mark.parametrize('field,value', [('speed', 0.0), ('time_scale', -1.0), ('odom_rate_hz', float('nan')),
                                         ('odom_noise_std', -0.1), ('team_wait_s', float('inf')),
                                         ('team_settle_s', -1.0), ('team_settle_s', float('nan')),
                                         ('max_planner_lag_s', -1.0), ('max_planner_lag_s', float('inf'))])
def test_bad_sim_config(field, value):
    import dataclasses
    with pytest.raises(ScenarioError, match=field):
        validate_config(dataclasses.replace(SimConfig(), **{field: value}))


def test_motion_straight_line_and_arrival(topo):
    sim = SimCore(topo, SimScenario(target_start=topo.index(17)), SimConfig(speed=1.0))
    assert sim.set_goal('robot1', 0.0, 4.0) is None          # node 1 (0,2) -> node 6 (0,4)
    assert sim.advance(1.0) == []
    x, y, yaw = sim.odom('robot1')
    assert (x, y) == pytest.approx((0.0, 3.0)) and yaw == pytest.approx(math.pi / 2)
    assert sim.probes('robot1', 0.0) == []                   # between nodes
    assert sim.advance(1.5) == ['robot1']
    assert sim.odom('robot1')[:2] == pytest.approx((0.0, 4.0))
    assert sim.robots['robot1'].node == topo.index(6)


def test_never_crosses_blocked_edge(topo):
    sc = scenario_from_dict({'edges': [{'edge': [3, 16], 'passable': False}, {'edge': [5, 8], 'passable': False}],
                             'target_start': 17}, topo)
    sim = SimCore(topo, sc, SimConfig(speed=1.0))
    sim.set_goal('robot2', 6.0, 2.0)                          # 2 -> 5
    sim.advance(5.0)
    assert sim.robots['robot2'].node == topo.index(5)
    assert sim.set_goal('robot2', 8.0, 2.0) is None          # 5 -> 8 blocked (non-vulnerable, sim only)
    for _ in range(10):
        assert sim.advance(1.0) == []
    assert sim.odom('robot2')[:2] == pytest.approx((6.0, 2.0))   # stays at the start of the edge


def test_refuses_non_neighbour_and_off_node_goals(topo):
    sim = SimCore(topo, SimScenario(), SimConfig())
    assert 'not a neighbour' in sim.set_goal('robot1', 12.0, 2.0)
    assert 'not at a map node' in sim.set_goal('robot1', 1.0, 1.0)
    assert 'not finite' in sim.set_goal('robot1', float('nan'), 1.0)
    assert 'unknown robot' in sim.set_goal('robot7', 0.0, 4.0)
    assert sim.robots['robot1'].goal == topo.index(1)


def test_odometry_noise(topo):
    sim = SimCore(topo, SimScenario(), SimConfig(odom_noise_std=0.05))
    xs = np.array([sim.odom('robot1')[:2] for _ in range(400)])
    assert 0.03 < xs[:, 0].std() < 0.07 and abs(xs[:, 1].mean() - 2.0) < 0.02


def test_probes_report_ground_truth_at_endpoint(topo):
    sc = scenario_from_dict({'edges': [{'edge': [3, 16], 'passable': False}]}, topo)
    sim = SimCore(topo, sc, SimConfig(speed=10.0))
    sim.set_goal('robot1', 2.0, 2.0)                           # 1 -> 3
    sim.advance(1.0)
    (p,) = sim.probes('robot1', 5.0)
    assert p.edge == (3, 16) and p.status == 'blocked' and p.reporter == 'robot1' and p.source == 'sim'


def test_team_step_waits_for_all_and_captures(topo):
    sim = SimCore(topo, scenario_from_dict({'target_start': 6}, topo), SimConfig())
    assert sim.on_robot_state(state('robot1', 6, 1), 1.0) == []           # robot2 not there yet
    out = sim.on_robot_state(state('robot2', 5, 1), 1.1)
    kinds = [m.KIND for m in out]
    assert kinds == ['target_found', 'mission_status']
    assert out[0].robot == 'robot1' and out[0].node == 6
    assert out[1].state == 'captured' and out[1].capture_time == 1
    assert sim.node_sequence() == [[1, 2], [6, 5]]


def test_log_records_carry_sim_and_wall_time(topo):
    """Every episode-log record: sim_time = simulated seconds advanced, clock = the ``now`` given (sim
    clock), wall_time = the wall clock's reading then."""
    walls = iter([7.0, 8.0, 9.0, 10.0])
    sim = SimCore(topo, scenario_from_dict({'target_start': 17}, topo), SimConfig(), now=100.0,
                  wall_clock=lambda: next(walls))
    sim.advance(0.5)
    sim.advance(1.25)
    sim.on_robot_state(state('robot1', 6, 1), 101.0)
    sim.on_robot_state(state('robot2', 5, 1), 102.5)
    start, step1 = sim.log
    assert (start['sim_time'], start['clock'], start['wall_time']) == (0.0, 100.0, 8.0)   # 7.0: the health mark
    assert step1['step'] == 1 and step1['sim_time'] == pytest.approx(1.75) and step1['clock'] == 102.5
    assert step1['wall_time'] == 9.0
    assert {'step', 'robots', 'target', 'reveals', 'captured', 'truth'} <= set(start)   # old fields kept


def test_silent_robot_counted_gone_stays_put(topo):
    sim = SimCore(topo, scenario_from_dict({'target_start': 7}, topo), SimConfig(robot_timeout_s=2.0), now=0.0)
    sim.on_robot_state(state('robot1', 6, 1), 0.5)
    assert sim.t == 0
    sim.robots['robot1'].heard = 2.9
    sim.check_liveness(3.0)                                   # robot2 silent for 3 s
    assert sim.t == 1 and sim.node_sequence()[-1] == [6, 2]


def test_target_motion_uses_env_rng(topo):
    """random-walk target: the sim's target sequence is the env's for the same seed and moves."""
    import dataclasses
    from topo_map.map_model import TargetMotion
    from stage_planner.core.env import EnvConfig, Scenario, SearchEnv
    walk = dataclasses.replace(topo, scenario=dataclasses.replace(topo.scenario, target_motion=TargetMotion('random_walk')),
                               _index={})
    sim = SimCore(walk, SimScenario(seed=5), SimConfig())
    env = SearchEnv(walk, EnvConfig(batch_size=1, seed=5))
    env.reset(Scenario(seed=5))
    assert sim.target == env.target[0]
    for step in range(1, 4):
        sim.on_robot_state(state('robot1', 1, step), 1.0)
        sim.on_robot_state(state('robot2', 2, step), 1.0)
        env.step(np.zeros((1, 2), np.int64))
        assert sim.target == env.target[0]


def test_bag_writer_round_trip(tmp_path):
    from rosbags.typesys import Stores, get_typestore
    from sim_bridge.bag_writer import BagWriter, read_bag
    ts = get_typestore(Stores.ROS2_JAZZY)
    String = ts.types['std_msgs/msg/String']
    w = BagWriter(str(tmp_path / 'bag'))
    for k in range(3):
        w.write('/stage/robot_state', 'std_msgs/msg/String', 1000 + k,
                ts.serialize_cdr(String(data=f'm{k}'), 'std_msgs/msg/String'))
    w.close()
    msgs = read_bag(str(tmp_path / 'bag'))
    assert [m.data for _, _, _, m in msgs] == ['m0', 'm1', 'm2']
    assert (tmp_path / 'bag' / 'bag.mcap').exists()


# ----------------------------------------------------------------------------- the node itself
SIM_BAD_ARGS = [
    (['-p', 'scenario:=/no/such/scenario.yaml'], 'cannot read scenario'),
    (['-p', 'time_scale:=-2.0'], 'parameter time_scale'),
    (['-p', 'map:=no_such_map'], 'parameter map'),
    (['-p', 'speed:=fast'], 'parameter speed'),
]


@pytest.mark.ros
@pytest.mark.parametrize('args,needle', first_case_fast(SIM_BAD_ARGS))
def test_sim_node_bad_input_one_line(ros_env, args, needle):
    import os
    import subprocess
    import sys
    r = subprocess.run([sys.executable, '-m', 'sim_bridge.sim_node', '--ros-args'] + args, capture_output=True,
                       text=True, timeout=60, env=os.environ.copy())
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
    assert lines[0].startswith('sim-bridge:') and 'Traceback' not in r.stderr + r.stdout


@pytest.mark.ros
@pytest.mark.parametrize('args,needle', SIM_BAD_ARGS)
def test_sim_node_main_in_process_bad_input_one_line(ros_env, call_main, args, needle):
    """The same cases through ``sim_node.main`` in this process (what the console script runs)."""
    from sim_bridge import sim_node
    code, out, err = call_main(sim_node.main, ['sim-bridge', '--ros-args'] + args)
    lines = [l for l in err.splitlines() if l.strip()]
    assert code == 2 and len(lines) == 1 and needle in lines[0], err
    assert lines[0].startswith('sim-bridge:') and 'Traceback' not in err + out


@pytest.mark.ros
def test_sim_node_main_in_process_bad_scenario_content_one_line(ros_env, call_main, tmp_path):
    from sim_bridge import sim_node
    f = tmp_path / 's.yaml'
    f.write_text('edges: [{edge: [1, 17], passable: false}]\n')
    code, _, err = call_main(sim_node.main, ['sim-bridge', '--ros-args', '-p', f'scenario:={f}'])
    lines = [l for l in err.splitlines() if l.strip()]
    assert code == 2 and len(lines) == 1 and 'is not an edge' in lines[0], err


@pytest.mark.ros
@pytest.mark.slow
def test_sim_node_bad_scenario_content_one_line(ros_env, tmp_path):
    import os
    import subprocess
    import sys
    f = tmp_path / 's.yaml'
    f.write_text('edges: [{edge: [1, 17], passable: false}]\n')
    r = subprocess.run([sys.executable, '-m', 'sim_bridge.sim_node', '--ros-args', '-p', f'scenario:={f}'],
                       capture_output=True, text=True, timeout=60, env=os.environ.copy())
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and len(lines) == 1 and 'is not an edge' in lines[0], r.stderr


def stamped(robot, node, step, stamp):
    return RobotState(robot=robot, node=node, goal=node, step=step, mode='arrived', alive=True, stamp=stamp)


def test_clock_waits_for_a_planner_behind_it(topo):
    """hold_for: a live robot whose newest RobotState is stamped more than the lag bound behind the
    sim clock holds it; a fresh state (or an older one arriving late, which does not lower the
    newest stamp) releases it; a robot never heard, a gone one and the ended mission never hold."""
    cfg = SimConfig(max_planner_lag_s=5.0, time_scale=1.0, odom_rate_hz=20.0)
    sim = SimCore(topo, scenario_from_dict({'target_start': 17}, topo), cfg)
    assert sim.lag_bound() == 5.0 and sim.hold_for(100.0) == []          # no state yet: nothing to wait for
    sim.on_robot_state(stamped('robot1', 1, 0, 90.0), 100.0)
    assert sim.hold_for(100.0) == ['robot1'] and sim.held_ticks == 1    # its planner is 10 s behind
    assert sim.hold_for(94.9) == []                                      # within the bound
    sim.on_robot_state(stamped('robot1', 1, 0, 99.0), 100.0)
    sim.on_robot_state(stamped('robot1', 1, 0, 80.0), 100.0)             # a late, older heartbeat
    assert sim.hold_for(100.0) == [] and sim.robots['robot1'].stamp == 99.0
    sim.robots['robot1'].alive = False
    assert sim.hold_for(200.0) == []
    sim.robots['robot1'].alive = True
    sim.state = 'captured'
    assert sim.hold_for(200.0) == []


def test_clock_stops_waiting_for_a_silent_planner(topo):
    """A planner whose states stop coming (killed, stopped) holds the clock for at most
    HOLD_LIMIT_WALL_S worth of ticks; then robot_timeout_s takes over. A new state waits again."""
    from sim_bridge.sim_core import HOLD_LIMIT_WALL_S
    cfg = SimConfig(max_planner_lag_s=5.0, odom_rate_hz=20.0)
    sim = SimCore(topo, scenario_from_dict({'target_start': 17}, topo), cfg)
    sim.on_robot_state(stamped('robot2', 2, 0, 0.0), 0.0)
    patience = int(HOLD_LIMIT_WALL_S * cfg.odom_rate_hz)
    held = 0
    for _ in range(patience + 10):
        held += bool(sim.hold_for(60.0))
        sim.advance(0.0)                 # one tick of the node's timer, held
    assert held == patience + 1          # the ticks since its last state, then no more
    sim.on_robot_state(stamped('robot2', 2, 0, 1.0), 60.0)
    assert sim.hold_for(60.0) == ['robot2']


def test_lag_bound_is_at_least_three_ticks(topo):
    """At a fast time scale one tick is several simulated seconds, and a planner on the clock is a
    tick behind by construction: the bound grows with the tick so the clock is not held by that."""
    from sim_bridge.sim_core import PLANNER_LAG_TICKS
    cfg = SimConfig(max_planner_lag_s=5.0, time_scale=50.0, odom_rate_hz=20.0)
    sim = SimCore(topo, scenario_from_dict({'target_start': 17}, topo), cfg)
    assert sim.lag_bound() == pytest.approx(PLANNER_LAG_TICKS * 2.5)
    sim.on_robot_state(stamped('robot1', 1, 0, 100.0), 100.0)
    assert sim.hold_for(107.0) == [] and sim.hold_for(108.0) == ['robot1']


def test_clock_wait_off_and_in_health(topo):
    sim = SimCore(topo, scenario_from_dict({'target_start': 17}, topo), SimConfig(max_planner_lag_s=0.0),
                  wall_clock=iter([0.0, 0.0, 1.0]).__next__)
    sim.on_robot_state(stamped('robot1', 1, 0, 0.0), 0.0)
    assert sim.hold_for(1e6) == []                      # 0: never hold
    sim.cfg = SimConfig(max_planner_lag_s=5.0)
    for _ in range(20):                                 # one wall second at 20 Hz, every tick held
        sim.advance(0.0 if sim.hold_for(100.0) else 0.05)
    rtf, = [h for h in sim.health(1.0) if h.name == 'real-time factor']
    assert dict(rtf.values)['held_for_planners'] == '1.000' and 'waited for the planners at 100%' in rtf.message


@pytest.mark.ros
def test_sim_node_holds_its_clock_while_a_planner_is_behind(ros_env):
    """The node's tick advances the clock by time_scale x wall time, not at all while a planner's
    newest robot_state is older than the lag bound, and again once a fresh one has come."""
    import time
    from std_msgs.msg import String
    from in_process import sim_with_probe
    from stage_msgs_py.codec import to_json
    with sim_with_probe(team_wait_s=0.0, time_scale=10.0, max_planner_lag_s=5.0) as (sim, _, _ex):
        def tick():
            time.sleep(0.02)
            sim._on_timer()
            return sim.clock_s
        before = tick()
        assert tick() > before                                          # no state yet: the clock runs
        while sim.clock_s < 20.0:
            tick()
        sim._on_state(String(data=to_json(stamped('robot1', 1, 0, sim.clock_s - 10.0))))
        held = tick()
        assert tick() == held and sim.sim.held_ticks == 2               # 10 s behind: held
        sim._on_state(String(data=to_json(stamped('robot1', 1, 0, held))))
        assert tick() > held                                            # caught up: runs again
