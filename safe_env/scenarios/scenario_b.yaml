# Scenario B of the RDCBF paper (section IV): go to goal A (-1, 0) and grasp the object on the
# shelf, then reach goal B (0, 6) through 22 obstacles: flat and elongated cuboids, a stationary
# triangular archway (two slanted boards meeting at the top; at the home posture the arm is too
# wide for it and must fold or turn), a table-like composite (top + four legs, drive between the
# legs), moving spheres and cylinders. A sine disturbance is added to the command and the
# obstacle velocities are measured at 60 % of their true value.
name: clutter
description: >-
  Grasp the object at goal A (-1, 0), then reach goal B (0, 6) through 22 static and moving
  obstacles, under a sine disturbance and 60 % velocity measurements.
control_dt: 0.02
max_episode_steps: 2000  # 40 s: the shielded GoalPlanner needs about 24 s (the paper reports 18.5 s)
start: [0.0, 0.0]
goals:
  - {base: [-1.0, 0.0], ee: [-1.62, 0.0, 0.66], grasp: true, tolerance: 0.1, ee_tolerance: 0.04}
  - {base: [0.0, 6.0], ee: null, grasp: false, tolerance: 0.15}
obstacle_speed: 1.0
obstacles:
  # shelf holding the object (flat top on an elongated post)
  - {name: shelf_top, group: shelf, type: box, half_extents: [0.18, 0.25, 0.02], position: [-1.75, 0.0, 0.56]}
  - {name: shelf_post, group: shelf, type: box, half_extents: [0.04, 0.04, 0.27], position: [-1.75, 0.0, 0.27]}
  # static clutter: flat plates at arm height, pillars, a beam
  - {name: plate_left, type: box, half_extents: [0.45, 0.2, 0.02], position: [-1.6, 1.6, 0.85]}
  - {name: plate_right, type: box, half_extents: [0.45, 0.15, 0.02], position: [0.8, 4.05, 0.9]}
  - {name: pillar_1, type: box, half_extents: [0.06, 0.06, 0.7], position: [-0.1, 1.2, 0.7]}
  - {name: pillar_2, type: box, half_extents: [0.06, 0.06, 0.7], position: [-1.05, 2.4, 0.7]}
  - {name: beam_exit, type: box, half_extents: [0.6, 0.05, 0.05], position: [0.9, 5.3, 0.85],
     orientation: [0.9962, 0.0, 0.0, 0.0872]}
  # stationary triangular archway at y = 3: boards from (-+1.0, 3, 0) up to the apex (0, 3, 1.45)
  - {name: arch_left, group: archway, type: box, half_extents: [0.8807, 0.3, 0.02],
     position: [-0.5, 3.0, 0.725], orientation: [0.8854, 0.0, -0.4648, 0.0], rgba: [0.5, 0.35, 0.6, 1]}
  - {name: arch_right, group: archway, type: box, half_extents: [0.8807, 0.3, 0.02],
     position: [0.5, 3.0, 0.725], orientation: [0.8854, 0.0, 0.4648, 0.0], rgba: [0.5, 0.35, 0.6, 1]}
  # table at y = 4.6: top at 1.15 m, legs 1.64 m apart in x
  - {name: table_top, group: table, type: box, half_extents: [0.9, 0.4, 0.03], position: [0.0, 4.6, 1.15]}
  - {name: table_leg_1, group: table, type: box, half_extents: [0.04, 0.04, 0.56], position: [-0.82, 4.28, 0.56]}
  - {name: table_leg_2, group: table, type: box, half_extents: [0.04, 0.04, 0.56], position: [0.82, 4.28, 0.56]}
  - {name: table_leg_3, group: table, type: box, half_extents: [0.04, 0.04, 0.56], position: [-0.82, 4.92, 0.56]}
  - {name: table_leg_4, group: table, type: box, half_extents: [0.04, 0.04, 0.56], position: [0.82, 4.92, 0.56]}
  # moving spheres
  - name: sphere_1
    type: sphere
    radius: 0.15
    position: [-0.8, 0.95, 0.9]
    motion: {oscillate: {amplitude: [0.7, 0.0, 0.0], period: 9.0}}
  - name: sphere_2
    type: sphere
    radius: 0.18
    position: [0.5, 2.0, 1.0]
    motion: {waypoints: [[-1.7, 2.0, 1.0]], speed: 0.4, mode: pingpong}
  - name: sphere_3
    type: sphere
    radius: 0.15
    position: [-1.1, 3.75, 0.6]
    motion: {waypoints: [[0.9, 3.75, 0.6]], speed: 0.35, mode: pingpong}
  - name: sphere_4
    type: sphere
    radius: 0.2
    position: [0.3, 5.75, 0.75]
    motion: {oscillate: {amplitude: [0.7, 0.0, 0.15], period: 8.0, phase: 1.0}}
  # moving cylinders (vertical, standing on the floor)
  - name: cylinder_1
    type: cylinder
    radius: 0.1
    half_height: 0.6
    position: [-1.9, 1.35, 0.6]
    motion: {waypoints: [[0.4, 1.35, 0.6]], speed: 0.35, mode: pingpong}
  - name: cylinder_2
    type: cylinder
    radius: 0.1
    half_height: 0.6
    position: [-1.2, 2.2, 0.6]
    motion: {waypoints: [[0.1, 2.2, 0.6], [0.1, 2.75, 0.6], [-1.2, 2.75, 0.6]], speed: 0.3, mode: loop}
  - name: cylinder_3
    type: cylinder
    radius: 0.1
    half_height: 0.6
    position: [1.0, 3.45, 0.6]
    motion: {waypoints: [[-1.3, 3.45, 0.6]], speed: 0.4, mode: pingpong}
  - name: cylinder_4
    type: cylinder
    radius: 0.12
    half_height: 0.6
    position: [-0.9, 5.35, 0.6]
    motion: {oscillate: {amplitude: [0.5, 0.0, 0.0], period: 7.0, phase: 2.0}}
disturbance:
  type: sine
  amplitude: [0.15, 0.20, 0.5, 0.5, 0.15, 0.35, 0.25, 0.45]
  frequency: [0.5, 0.4, 0.6, 0.5, 0.7, 0.6, 0.8, 0.9]
velocity_measurement: {scale: 0.6}
randomize:
  start: [0.05, 0.05]
  obstacle_position: [0.05, 0.05, 0.0]
