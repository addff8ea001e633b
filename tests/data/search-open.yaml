# A small search for tests and the notebook: a 40 m x 30 m hall with one concrete block and a steel
# drum, the paper's 7 robots starting in the south-west corner, a 1e9 Bq source nobody has located.
name: search-open
description: A small hall with a leak nobody has located (tests, notebook 04).
map:
  bounds: [[0, 40], [0, 30]]
  obstacles:
    - {type: box, name: block, center: [20, 12], size: [6, 3]}
    - {type: circle, name: drum, center: [31, 8], radius: 1.5}
formation:
  r: [[4, 0], [2, 2], [2, -2], [0, 2], [0, -2], [-2, 2], [-2, -2]]
  edges: [[0, 1], [0, 2], [0, 3], [0, 4], [1, 3], [2, 4], [2, 5], [3, 4], [3, 5], [1, 6], [4, 6], [5, 6]]
  leaders: [0, 1, 2]
  robot_radius: 0.3
mission:
  mode: search
  start: {position: [5, 5], heading: 0.0, scale: 1.0}
  scale_range: [0.4, 1.2]
planner:
  time_limit: 5
  seed: 1
radiation:
  sources:
    - {position: [30, 22], strength: 1.0e+9}
  shielding:
    default: concrete
    obstacles: {drum: steel}
search:
  time_budget: 400
  particles: 1500
