# Default parameters of sim_bridge (sim_bridge.sim_core.SimConfig documents each).
/**:
  ros__parameters:
    map: simple_case
    scenario: ''
    seed: -1
    speed: 1.0
    time_scale: 1.0
    odom_rate_hz: 20.0
    odom_noise_std: 0.0
    probe_period_s: 0.5
    robot_timeout_s: 30.0
    max_planner_lag_s: 5.0
    team_wait_s: 10.0
    team_settle_s: 1.0
    mission_id: ''
    out_dir: ''
    record_bag: true
