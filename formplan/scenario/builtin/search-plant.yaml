# A search on the paper's plant (He, Huo, Lin 2025, Sec. 4): the same map and formation, but nobody knows
# where the leak is. The formation starts at (5, 5) south of the wall; the source sits north of it, behind
# concrete, so the first readings see only background. Walls are concrete, the tanks steel.
# The wall across the plant has one gap, 3.4 m wide and 4 m long: the nominal formation (4.6 m wide
# with its robots) does not fit through it; scaled to 0.5 (2.6 m wide) it does.
name: search-plant
description: The paper's plant with a leak nobody has located, behind the wall; find it and surround it.
map:
  # The plant is 100 m x 100 m; the map keeps a 1 m apron around it because the paper's robot 5
  # starts at (0, 1) and its sphere would otherwise stick out of the map.
  bounds: [[-1, 101], [-1, 101]]
  obstacles:
    - {type: circle, name: reactor-containment, center: [25, 28], radius: 10}
    - {type: box, name: turbine-hall, center: [75, 22], size: [30, 16]}
    - {type: circle, name: coolant-tank-a, center: [50, 30], radius: 3}
    - {type: box, name: auxiliary-building, center: [28, 78], size: [20, 10], angle: 0.5}
    - {type: polygon, name: spent-fuel-building, points: [[62, 72], [74, 70], [80, 80], [70, 88], [60, 82]]}
    - {type: circle, name: coolant-tank-b, center: [86, 62], radius: 3}
    - {type: box, name: wall-west, center: [28.8, 50], size: [59.6, 4]}
    - {type: box, name: wall-east, center: [81.5, 50], size: [39.0, 4]}
    - {type: circle, name: leaking-tank, center: [95, 95], radius: 0.5}
formation:
  # Zhao (2018)'s 7-agent nominal shape and graph; robots 0-2 are the leaders.
  r: [[4, 0], [2, 2], [2, -2], [0, 2], [0, -2], [-2, 2], [-2, -2]]
  edges: [[0, 1], [0, 2], [0, 3], [0, 4], [1, 3], [2, 4], [2, 5], [3, 4], [3, 5], [1, 6], [4, 6], [5, 6]]
  leaders: [0, 1, 2]
  robot_radius: 0.3
  initial_positions: [[5, 5], [2.5, 3.5], [6.5, 2.5], [1, 2.5], [6, 1], [0, 1], [5, 0]]
mission:
  mode: search
  start: {position: [5, 5], heading: 0.0, scale: 1.0}
  scale_range: [0.4, 1.2]
  robot_margin: 0.1
planner:
  name: corridor
  time_limit: 10
  seed: 1
control:
  dt: 0.05
  v_max: 1.0
radiation:
  sources:
    - {position: [70, 62], strength: 1.0e+9}
  shielding:
    default: concrete
    obstacles: {coolant-tank-a: steel, coolant-tank-b: steel, leaking-tank: steel}
search:
  strategy: information
  stop_radius: 1.0
  time_budget: 1200
  dose_budget: 100
