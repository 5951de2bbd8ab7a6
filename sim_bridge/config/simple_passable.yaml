# sim_bridge scenario: the STAGE simple case with the shortcut (3,16) open.
# edges: true status of vulnerable edges (others drawn from the map prior with the seed);
#        a non-vulnerable edge listed passable: false is blocked in the sim only (the planners'
#        watchdog has to find it). target_start: node id (default drawn from the prior).
map: simple_case
seed: 0
edges:
  - {edge: [3, 16], passable: true}
target_start: 17
