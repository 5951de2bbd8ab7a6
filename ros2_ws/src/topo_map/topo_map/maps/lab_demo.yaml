# lab_demo: converted from shared/reference/graphs/lab_demo.json by scripts/convert_reference_maps.py
# origin: Reconstructed from the text of Section VI of the STAGE paper (Figs. 6-7 are not available): 16 nodes, robots start at nodes 1 and 4, target at node 10 (60%) or node 16 (40%), vulnerable edge (8,15); when robot 1 confirms (8,15) passable robot 2 goes via node 8, otherwise it takes a longer conservative route.
format: stage_topo_map
version: 1
name: lab_demo
frame_id: map
arrival_radius: 0.3
nodes:
- {id: 1, x: 5.0, y: 0.0}
- {id: 2, x: 2.5, y: 2.0}
- {id: 3, x: 0.0, y: 2.0}
- {id: 4, x: 0.0, y: 0.0}
- {id: 5, x: 0.0, y: 4.0}
- {id: 6, x: 0.0, y: 6.0}
- {id: 7, x: 0.0, y: 8.0}
- {id: 8, x: 5.0, y: 2.0}
- {id: 9, x: 7.5, y: 2.0}
- {id: 10, x: 10.0, y: 2.0}
- {id: 11, x: 2.5, y: 8.0}
- {id: 12, x: 5.0, y: 8.0}
- {id: 13, x: 7.5, y: 8.0}
- {id: 14, x: 10.0, y: 8.0}
- {id: 15, x: 7.0, y: 5.0}
- {id: 16, x: 10.0, y: 5.0}
edges:
- [1, 8]
- [8, 9]
- [9, 10]
- [4, 3]
- [3, 2]
- [2, 8]
- [8, 15]
- [15, 16]
- [3, 5]
- [5, 6]
- [6, 7]
- [7, 11]
- [11, 12]
- [12, 13]
- [13, 14]
- [14, 15]
vulnerable_edges:
- edge: [8, 15]
  p: 0.5
scenario:
  robots:
  - {name: robot1, start: 1}
  - {name: robot2, start: 4}
  target_prior: {10: 0.6, 16: 0.4}
  target_motion: {model: stationary}
  horizon: 20
