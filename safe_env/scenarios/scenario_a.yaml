# Scenario A of the RDCBF paper (section IV): from (0, 0) to (0, 2) while two spheres and two
# cylinders move toward the robot. Motion velocities below are unit directions (1 m/s): the
# obstacle speed is `obstacle_speed` (0.4 m/s by default; gymnasium.make(..., obstacle_speed=v)
# sweeps it for Table I). Driving straight to the goal meets the head-on sphere at arm height
# and the crossing cylinder; there is room to pass by the side and by ducking the arm.
name: approach
description: >-
  Reach (0, 2) from (0, 0); two spheres and two cylinders approach the robot at obstacle_speed.
control_dt: 0.02
max_episode_steps: 500
start: [0.0, 0.0]
goals:
  - {base: [0.0, 2.0], ee: null, grasp: false, tolerance: 0.1}
obstacle_speed: 0.4
obstacles:
  - name: sphere_head
    type: sphere
    radius: 0.18
    position: [0.05, 3.0, 0.95]
    motion: {velocity: [0.0, -1.0, 0.0]}
  - name: sphere_side
    type: sphere
    radius: 0.2
    position: [1.35, 2.3, 0.55]
    motion: {velocity: [-0.8, -0.6, 0.0]}
  - name: cylinder_left
    type: cylinder
    radius: 0.12
    half_height: 0.7
    position: [-1.1, 1.3, 0.7]
    motion: {velocity: [1.0, 0.0, 0.0]}
  - name: cylinder_right
    type: cylinder
    radius: 0.12
    half_height: 0.7
    position: [1.0, 2.7, 0.7]
    motion: {velocity: [-0.6, -0.8, 0.0]}
disturbance: {type: none}
velocity_measurement: {scale: 1.0}
randomize:
  start: [0.05, 0.05]
  obstacle_position: [0.1, 0.1, 0.05]
