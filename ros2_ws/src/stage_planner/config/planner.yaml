# The defaults of every stage_planner parameter, and their only source: the node, the launch files,
# stage-bringup and the docs table read them from here (installed to share/stage_planner/config).
# Types, meanings and ranges: stage_planner/runtime/parameters.py (PARAMETERS); `ros2 param describe`
# shows them on a running node. Give the robot (and usually the policy) per robot:
#   -p robot:=robot1 -p policy:=policies/simple_case/p05.pt
# Times are seconds of the node clock (simulated seconds under use_sim_time).
/**:
  ros__parameters:
    robot: ''
    map: simple_case
    policy: baseline:optimistic
    lookahead_samples: 0
    passable_prob: -1.0
    num_robots: 0
    horizon: 0
    goal_backend: pose_topic
    arrival_radius: 0.0
    timing: lockstep
    teammate_timeout_s: 30.0
    nav_timeout_s: 20.0
    progress_epsilon: 0.05
    probe_timeout_s: 2.0
    startup_wait_s: 3.0
    async_stay_s: 1.0
    decision_period_s: 0.05
    state_period_s: 1.0
    odom_max_factor: 3.0
    max_speed: 2.0
    warn_throttle_s: 2.0
    seed: 0
    state_file: ''
    resume_max_age_s: 600.0
    mission_id: ''
    autostart: true
