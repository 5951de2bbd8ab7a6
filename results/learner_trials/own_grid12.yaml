format: stage_topo_map
version: 1
name: own_grid12
frame_id: map
arrival_radius: 0.3
nodes:
- {id: 1, x: 0.0, y: 0.0}
- {id: 2, x: 2.0, y: 0.0}
- {id: 3, x: 4.0, y: 0.0}
- {id: 4, x: 6.0, y: 0.0}
- {id: 5, x: 0.0, y: 2.0}
- {id: 6, x: 2.0, y: 2.0}
- {id: 7, x: 4.0, y: 2.0}
- {id: 8, x: 6.0, y: 2.0}
- {id: 9, x: 0.0, y: 4.0}
- {id: 10, x: 2.0, y: 4.0}
- {id: 11, x: 4.0, y: 4.0}
- {id: 12, x: 6.0, y: 4.0}
edges:
- [1, 2]
- [1, 5]
- [2, 3]
- [2, 6]
- [3, 4]
- [3, 7]
- [4, 8]
- [5, 6]
- [5, 9]
- [6, 7]
- [6, 10]
- [7, 8]
- [7, 11]
- [8, 12]
- [9, 10]
- [10, 11]
- [11, 12]
vulnerable_edges:
- edge: [2, 6]
  p: 0.8
- edge: [6, 7]
  p: 0.8
scenario:
  robots:
  - {name: robot1, start: 1}
  - {name: robot2, start: 1}
  - {name: robot3, start: 12}
  target_prior: {7: 0.5, 10: 0.3, 4: 0.2}
  target_motion: {model: stationary}
  horizon: 15
