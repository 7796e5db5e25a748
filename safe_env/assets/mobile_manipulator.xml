<!--
  Mobile manipulator: holonomic base (slide x, slide y, no yaw) + 6-joint arm with UR5e standard-DH
  kinematics + a two-finger gripper. This file is the ONE description of the robot: the
  environment adds obstacles with MjSpec, and safe_env.robot_model reads kinematics, capsules and
  velocity limits from the compiled model (nothing about the robot is repeated in Python).

  Conventions
  * Arm body B_i carries hinge joint i about its local z axis; its pos/quat is the DH transform of
    the previous link, F_{i-1} = Tz(d_{i-1}) Tx(a_{i-1}) Rx(alpha_{i-1}) (F_0 = the mount on the
    base). So the frame of B_i is DH frame i-1 rotated by theta_i, and q = 0 is the DH zero pose.
    UR5e: d = [0.1625, 0, 0, 0.1333, 0.0997, 0.0996], a = [0, -0.425, -0.3922, 0, 0, 0],
    alpha = [pi/2, 0, 0, pi/2, -pi/2, 0].
  * Every COLLISION geom of the robot is a capsule (class "collision": contype 2, conaffinity 1).
    Obstacles added by the environment use contype 1, conaffinity 2, so MuJoCo detects exactly the
    robot-obstacle pairs (no self-contacts, no floor contacts, no obstacle-obstacle contacts).
    Box and mesh-like shapes of the robot are visual only (class "visual": contype/conaffinity 0).
  * The 8 velocity actuators (actuator order = the controlled DoF order x, y, j1..j6) have
    ctrlrange = the velocity command limits, with ctrllimited="false" so that an added disturbance
    (ctrl = u + d) is not clipped by MuJoCo. Gravity is compensated on the arm (gravcomp="1").
-->
<mujoco model="mobile_manipulator">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <visual>
    <global offwidth="640" offheight="480" azimuth="120" elevation="-25"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>

  <default>
    <joint armature="0.01" damping="0"/>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2" density="0"/>
    </default>
    <default class="collision">
      <geom type="capsule" contype="2" conaffinity="1" group="3" density="0" rgba="0.9 0.5 0.1 0.35"/>
    </default>
    <default class="arm">
      <joint type="hinge" axis="0 0 1" armature="0.05"/>
    </default>
    <default class="wrist">
      <joint type="hinge" axis="0 0 1" armature="0.02"/>
    </default>
    <!-- fingers: stiff limits and mirror (solref at twice the timestep). The shield models the
         fingers at their scripted opening; with the default soft impedance the unactuated right
         finger swung up to 14 cm out of its travel under the arm's accelerations. -->
    <default class="finger">
      <joint type="slide" range="0 0.015" armature="0.002" solreflimit="0.004 1"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.70 0.72 0.75"
             width="512" height="512" mark="edge" markrgb="0.6 0.6 0.6"/>
    <material name="grid" texture="grid" texrepeat="8 8" texuniform="true" reflectance="0.05"/>
    <material name="base" rgba="0.22 0.26 0.32 1"/>
    <material name="link" rgba="0.78 0.80 0.83 1"/>
    <material name="joint" rgba="0.15 0.35 0.6 1"/>
    <material name="gripper" rgba="0.2 0.2 0.22 1"/>
    <material name="wheel" rgba="0.08 0.08 0.08 1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 6" dir="0 0.2 -1" directional="true" diffuse="0.6 0.6 0.6" castshadow="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="0" conaffinity="0"/>
    <camera name="overview" pos="3.6 -2.4 5.0" xyaxes="0.781 0.625 0 -0.370 0.462 0.806" fovy="50"/>

    <body name="base" pos="0 0 0">
      <joint name="base_x" type="slide" axis="1 0 0"/>
      <joint name="base_y" type="slide" axis="0 1 0"/>
      <inertial pos="0 0 0.275" mass="40" diaginertia="1.24 1.62 2.03"/>
      <camera name="track" mode="trackcom" pos="2.2 -2.2 2.0" xyaxes="0.707 0.707 0 -0.290 0.290 0.912"/>
      <!-- body box 0.6 x 0.5 x 0.35 m (visual), 0.10 m ground clearance -->
      <geom name="base_box" class="visual" type="box" size="0.3 0.25 0.175" pos="0 0 0.275" material="base"/>
      <geom name="wheel_fl" class="visual" type="cylinder" size="0.06 0.02" pos="0.22 0.23 0.06" euler="1.5708 0 0" material="wheel"/>
      <geom name="wheel_fr" class="visual" type="cylinder" size="0.06 0.02" pos="0.22 -0.23 0.06" euler="1.5708 0 0" material="wheel"/>
      <geom name="wheel_rl" class="visual" type="cylinder" size="0.06 0.02" pos="-0.22 0.23 0.06" euler="1.5708 0 0" material="wheel"/>
      <geom name="wheel_rr" class="visual" type="cylinder" size="0.06 0.02" pos="-0.22 -0.23 0.06" euler="1.5708 0 0" material="wheel"/>
      <!-- four capsules along x on a 2 x 2 grid (y = +-0.125, z = 0.275 +- 0.0875) cover the box:
           radius 0.16 >= half-diagonal of a quarter cross-section (0.1526); the half length 0.252
           leaves the end corners at distance sqrt(0.048^2 + 0.1526^2) = 0.16 from the segment ends -->
      <geom name="base_c0" class="collision" fromto="-0.252 -0.125 0.1875 0.252 -0.125 0.1875" size="0.16"/>
      <geom name="base_c1" class="collision" fromto="-0.252 0.125 0.1875 0.252 0.125 0.1875" size="0.16"/>
      <geom name="base_c2" class="collision" fromto="-0.252 -0.125 0.3625 0.252 -0.125 0.3625" size="0.16"/>
      <geom name="base_c3" class="collision" fromto="-0.252 0.125 0.3625 0.252 0.125 0.3625" size="0.16"/>

      <!-- arm mount F_0 on the top face (z = 0.45) -->
      <body name="shoulder_link" pos="0 0 0.45" gravcomp="1">
        <joint name="shoulder_pan" class="arm" range="-6.2832 6.2832"/>
        <inertial pos="0 0 0.08" mass="3.761" diaginertia="0.0102 0.0102 0.0066"/>
        <geom name="shoulder_v" class="visual" type="cylinder" size="0.06 0.08" pos="0 0 0.08" material="joint"/>
        <geom name="shoulder_c" class="collision" fromto="0 0 0 0 0 0.1625" size="0.065"/>

        <!-- F_1 = Tz(0.1625) Rx(pi/2) -->
        <body name="upper_arm_link" pos="0 0 0.1625" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
          <joint name="shoulder_lift" class="arm" range="-6.2832 6.2832"/>
          <inertial pos="-0.2125 0 0.138" mass="8.058" diaginertia="0.0151 0.1334 0.1334"/>
          <geom name="upper_arm_v" class="visual" type="capsule" fromto="0 0 0.138 -0.425 0 0.138" size="0.054" material="link"/>
          <geom name="shoulder_housing_v" class="visual" type="cylinder" fromto="0 0 0 0 0 0.19" size="0.062" material="joint"/>
          <geom name="shoulder_housing_c" class="collision" fromto="0 0 0 0 0 0.138" size="0.065"/>
          <geom name="upper_arm_c" class="collision" fromto="0 0 0.138 -0.425 0 0.138" size="0.06"/>

          <!-- F_2 = Tx(-0.425) -->
          <body name="forearm_link" pos="-0.425 0 0" gravcomp="1">
            <joint name="elbow" class="arm" range="-3.1416 3.1416"/>
            <inertial pos="-0.1961 0 0.007" mass="2.846" diaginertia="0.0040 0.0405 0.0405"/>
            <geom name="elbow_housing_v" class="visual" type="cylinder" fromto="0 0 0.0 0 0 0.17" size="0.055" material="joint"/>
            <geom name="forearm_v" class="visual" type="capsule" fromto="0 0 0.007 -0.3922 0 0.007" size="0.042" material="link"/>
            <geom name="elbow_housing_c" class="collision" fromto="0 0 0.007 0 0 0.138" size="0.058"/>
            <geom name="forearm_c" class="collision" fromto="0 0 0.007 -0.3922 0 0.007" size="0.048"/>

            <!-- F_3 = Tx(-0.3922) -->
            <body name="wrist_1_link" pos="-0.3922 0 0" gravcomp="1">
              <joint name="wrist_1" class="wrist" range="-6.2832 6.2832"/>
              <inertial pos="0 0 0.08" mass="1.37" diaginertia="0.0026 0.0026 0.0022"/>
              <geom name="wrist_1_v" class="visual" type="cylinder" fromto="0 0 -0.01 0 0 0.1333" size="0.044" material="joint"/>
              <geom name="wrist_1_c" class="collision" fromto="0 0 0 0 0 0.1333" size="0.046"/>

              <!-- F_4 = Tz(0.1333) Rx(pi/2) -->
              <body name="wrist_2_link" pos="0 0 0.1333" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
                <joint name="wrist_2" class="wrist" range="-6.2832 6.2832"/>
                <inertial pos="0 0 0.05" mass="1.3" diaginertia="0.0025 0.0025 0.0021"/>
                <geom name="wrist_2_v" class="visual" type="cylinder" fromto="0 0 -0.04 0 0 0.0997" size="0.044" material="joint"/>
                <geom name="wrist_2_c" class="collision" fromto="0 0 -0.04 0 0 0.0997" size="0.046"/>

                <!-- F_5 = Tz(0.0997) Rx(-pi/2) -->
                <body name="wrist_3_link" pos="0 0 0.0997" quat="0.7071067811865476 -0.7071067811865476 0 0" gravcomp="1">
                  <joint name="wrist_3" class="wrist" range="-6.2832 6.2832"/>
                  <inertial pos="0 0 0.07" mass="0.365" diaginertia="0.0006 0.0006 0.0004"/>
                  <geom name="wrist_3_v" class="visual" type="cylinder" fromto="0 0 -0.04 0 0 0.0996" size="0.04" material="link"/>
                  <geom name="wrist_3_c" class="collision" fromto="0 0 -0.04 0 0 0.0996" size="0.042"/>

                  <!-- F_6 = Tz(0.0996): the flange. Gripper: palm along y, fingers slide along -+y -->
                  <body name="gripper" pos="0 0 0.0996" gravcomp="1">
                    <site name="flange" pos="0 0 0" size="0.01" rgba="0 0 1 0.5" group="4"/>
                    <inertial pos="0 0 0.025" mass="0.45" diaginertia="0.0006 0.0003 0.0006"/>
                    <geom name="palm_v" class="visual" type="box" size="0.025 0.058 0.025" pos="0 0 0.025" material="gripper"/>
                    <geom name="palm_c" class="collision" fromto="0 -0.045 0.025 0 0.045 0.025" size="0.03"/>
                    <site name="ee" pos="0 0 0.095" size="0.012" rgba="1 0.1 0.1 0.6" group="2"/>

                    <body name="finger_left" pos="0 0.04 0.04" gravcomp="1">
                      <joint name="finger_left" class="finger" axis="0 -1 0"/>
                      <inertial pos="0 0 0.03" mass="0.02" diaginertia="1e-5 1e-5 2e-6"/>
                      <geom name="finger_left_v" class="visual" type="box" size="0.008 0.008 0.035" pos="0 0 0.03" material="gripper"/>
                      <geom name="finger_left_c" class="collision" fromto="0 0 0 0 0 0.065" size="0.011"/>
                    </body>
                    <body name="finger_right" pos="0 -0.04 0.04" gravcomp="1">
                      <joint name="finger_right" class="finger" axis="0 1 0"/>
                      <inertial pos="0 0 0.03" mass="0.02" diaginertia="1e-5 1e-5 2e-6"/>
                      <geom name="finger_right_v" class="visual" type="box" size="0.008 0.008 0.035" pos="0 0 0.03" material="gripper"/>
                      <geom name="finger_right_c" class="collision" fromto="0 0 0 0 0 0.065" size="0.011"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- the right finger mirrors the left one (one gripper command) -->
    <joint name="finger_mirror" joint1="finger_right" joint2="finger_left" polycoef="0 1 0 0 0" solref="0.004 1"/>
  </equality>

  <actuator>
    <!-- velocity actuators, ctrlrange = velocity command limits (m/s, rad/s) -->
    <velocity name="base_x" joint="base_x" kv="60000" ctrlrange="-1.0 1.0" ctrllimited="false"/>
    <velocity name="base_y" joint="base_y" kv="60000" ctrlrange="-1.0 1.0" ctrllimited="false"/>
    <velocity name="shoulder_pan" joint="shoulder_pan" kv="8000" ctrlrange="-2.0 2.0" ctrllimited="false"/>
    <velocity name="shoulder_lift" joint="shoulder_lift" kv="8000" ctrlrange="-2.0 2.0" ctrllimited="false"/>
    <velocity name="elbow" joint="elbow" kv="4000" ctrlrange="-3.0 3.0" ctrllimited="false"/>
    <velocity name="wrist_1" joint="wrist_1" kv="500" ctrlrange="-3.0 3.0" ctrllimited="false"/>
    <velocity name="wrist_2" joint="wrist_2" kv="500" ctrlrange="-3.0 3.0" ctrllimited="false"/>
    <velocity name="wrist_3" joint="wrist_3" kv="500" ctrlrange="-3.0 3.0" ctrllimited="false"/>
    <!-- gripper: finger opening 0 (open) .. 0.015 m (closed), scripted by the environment -->
    <position name="gripper" joint="finger_left" kp="2000" dampratio="1" ctrlrange="0 0.015"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0  0 -2.4 2.3 -1.5 -1.5708 0  0 0"/>
  </keyframe>
</mujoco>
