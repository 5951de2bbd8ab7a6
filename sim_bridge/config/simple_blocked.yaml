# sim_bridge scenario: the STAGE simple case with the shortcut (3,16) blocked (format: simple_passable.yaml).
map: simple_case
seed: 0
edges:
  - {edge: [3, 16], passable: false}
target_start: 17
