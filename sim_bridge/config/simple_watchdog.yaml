# sim_bridge scenario: (3,16) passable but the non-vulnerable edge (5,8) physically blocked: the
# planners think it passable, the sim refuses to move the robot, the watchdog reports it blocked.
map: simple_case
seed: 0
edges:
  - {edge: [3, 16], passable: true}
  - {edge: [5, 8], passable: false}
target_start: 17
