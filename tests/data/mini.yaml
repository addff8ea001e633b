name: mini
map:
  bounds: [[0, 34], [0, 34]]
  obstacles:
    - {type: box, name: block, center: [17, 13], size: [6, 4]}
    - {type: circle, name: tank, center: [27, 27], radius: 0.5}
formation:
  r: [[4, 0], [2, 2], [2, -2], [0, 2], [0, -2], [-2, 2], [-2, -2]]
  edges: [[0, 1], [0, 2], [0, 3], [0, 4], [1, 3], [2, 4], [2, 5], [3, 4], [3, 5], [1, 6], [4, 6], [5, 6]]
  leaders: [0, 1, 2]
  robot_radius: 0.3
  initial_positions: [[6, 6], [3.5, 4.5], [7.5, 3.5], [2, 3.5], [7, 2], [1, 2], [6, 1]]
mission:
  start: {position: [6, 6], heading: 0.0, scale: 1.0}
  goal: {position: [27, 27], heading: 0.7853981633974483, scale: 1.0}
planner: {name: rrtconnect, time_limit: 3, seed: 1}
radiation:
  sources: [{position: [27, 27], strength: 1.0e+8}]
