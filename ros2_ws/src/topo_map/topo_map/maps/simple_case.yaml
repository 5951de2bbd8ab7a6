# simple_case: converted from shared/reference/graphs/simple_case.json by scripts/convert_reference_maps.py
# origin: Reconstructed from the text of the STAGE paper (Fig. 1 caption and Section V-A); the figure itself is not available.
format: stage_topo_map
version: 1
name: simple_case
frame_id: map
arrival_radius: 0.3
nodes:
- {id: 1, x: 0.0, y: 2.0}
- {id: 2, x: 6.0, y: 0.0}
- {id: 3, x: 2.0, y: 2.0}
- {id: 4, x: 4.0, y: 2.0}
- {id: 5, x: 6.0, y: 2.0}
- {id: 6, x: 0.0, y: 4.0}
- {id: 7, x: 0.0, y: 6.0}
- {id: 8, x: 8.0, y: 2.0}
- {id: 9, x: 10.0, y: 2.0}
- {id: 10, x: 12.0, y: 2.0}
- {id: 11, x: 12.0, y: 0.0}
- {id: 12, x: 12.0, y: -2.0}
- {id: 13, x: 10.0, y: -2.0}
- {id: 14, x: 8.0, y: -2.0}
- {id: 15, x: 6.0, y: -2.0}
- {id: 16, x: 4.0, y: -2.0}
- {id: 17, x: 2.0, y: -2.0}
edges:
- [1, 3]
- [1, 6]
- [3, 6]
- [6, 7]
- [2, 5]
- [5, 4]
- [4, 3]
- [3, 16]
- [5, 8]
- [8, 9]
- [9, 10]
- [10, 11]
- [11, 12]
- [12, 13]
- [13, 14]
- [14, 15]
- [15, 16]
- [16, 17]
vulnerable_edges:
- edge: [3, 16]
  p: 0.5
scenario:
  robots:
  - {name: robot1, start: 1}
  - {name: robot2, start: 2}
  target_prior: {7: 0.6, 17: 0.4}
  target_motion: {model: stationary}
  horizon: 20
