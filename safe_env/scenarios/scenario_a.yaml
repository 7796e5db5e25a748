# Scenario A of the RDCBF paper (section IV): from (0, 0) to (0, 2) while two spheres and two
# cylinders move toward the robot. Motion velocities below are unit directions (1 m/s): the
# obstacle speed is `obstacle_speed` (0.4 m/s by default; gymnasium.make(..., obstacle_speed=v)
# sweeps it for Table I). Driving straight to the goal meets them; slowing down and stepping
# aside lets them pass.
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
  # All four come from the goal side and cross the straight path while the robot is on it; the
  # layout was chosen (by a seeded search, see the README) so that GoalPlanner collides on every
  # seed without a shield and reaches the goal collision-free on every seed with rdcbf.
  # Each `position` is the point where the obstacle crosses the straight start-goal line, at its
  # `anchor_time`: an obstacle_speed sweep (Table I) keeps where and when each one crosses and
  # changes only how fast it comes (at 0.4 m/s these are the search's original trajectories;
  # with a start position instead, fast obstacles would be gone before the robot arrives).
  - name: sphere_head
    type: sphere
    radius: 0.18
    position: [-0.013886, 1.18467, 0.95]
    motion: {velocity: [0.326114, -0.945330, 0.0], anchor_time: 2.5}
  - name: sphere_side
    type: sphere
    radius: 0.2
    position: [0.0038648, 2.4007184, 0.55]
    motion: {velocity: [0.623108, -0.782136, 0.0], anchor_time: 1.5}
  - name: cylinder_left
    type: cylinder
    radius: 0.12
    half_height: 0.7
    position: [-0.0330344, 2.1803856, 0.7]
    motion: {velocity: [0.996207, -0.087018, 0.0], anchor_time: 2.0}
  - name: cylinder_right
    type: cylinder
    radius: 0.12
    half_height: 0.7
    position: [0.028695, 1.814555, 0.7]
    motion: {velocity: [-0.962610, -0.270890, 0.0], anchor_time: 1.25}
disturbance: {type: none}
velocity_measurement: {scale: 1.0}
randomize:
  start: [0.05, 0.05]
  obstacle_position: [0.1, 0.1, 0.05]
