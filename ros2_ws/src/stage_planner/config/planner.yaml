# Default parameters of every stage_planner node (stage_planner.runtime.planner_config.PlannerConfig
# documents each). Give the robot and policy per robot: -p robot:=robot1 -p policy:=...
/**:
  ros__parameters:
    map: simple_case
    policy: baseline:optimistic
    goal_backend: pose_topic
    arrival_radius: 0.0        # 0 = the map's
    timing: lockstep
    teammate_timeout_s: 30.0
    nav_timeout_s: 20.0
    probe_timeout_s: 2.0
    startup_wait_s: 3.0
    async_stay_s: 1.0          # async only: duration of a stay
    decision_period_s: 0.05
    state_period_s: 1.0
