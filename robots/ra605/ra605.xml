<mujoco model="ra605_710_gc_xeg32">
  <!-- HIWIN RA605-710-GC with a HIWIN XEG-32 gripper. README.md gives the source of every number
       and says which are estimates. Joint angles in radians (HIWIN's limits, in degrees, in the
       README); the code uses this file as it is, and Pinocchio is built from it too. -->
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="ra605">
      <site size="0.005" group="4" rgba="1 0.3 0.1 1"/>
      <!-- Position servos (estimates): joint damping is 5 % of the actuator's kv; armature is the
           gearbox's reflected rotor inertia. -->
      <default class="size1">
        <joint damping="25" armature="1"/>
        <position kp="20000" kv="500" forcerange="-500 500" inheritrange="1"/>
      </default>
      <default class="size2">
        <joint damping="15" armature="0.6"/>
        <position kp="15000" kv="300" forcerange="-300 300" inheritrange="1"/>
      </default>
      <default class="size3">
        <joint damping="2.5" armature="0.15"/>
        <position kp="3000" kv="50" forcerange="-100 100" inheritrange="1"/>
      </default>
      <default class="size4">
        <joint damping="0.75" armature="0.04"/>
        <position kp="1000" kv="15" forcerange="-60 60" inheritrange="1"/>
      </default>
      <!-- Each jaw travels 16 mm; the damping (grip force / top speed, 60 N / 0.08 m/s) caps the
           free jaw speed at the XEG-32's 80 mm/s. -->
      <default class="jaw">
        <joint type="slide" range="0 0.016" damping="750" armature="0.01"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" density="0" rgba="0.6 0.2 0.2 0.4"/>
        <default class="jaw_pad">
          <geom condim="4" friction="1.5 0.02 0.001" solref="0.004 1" solimp="0.95 0.99 0.001" priority="1"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="arm_white" rgba="0.92 0.92 0.9 1"/>
    <material name="arm_grey" rgba="0.55 0.57 0.6 1"/>
    <material name="flange_dark" rgba="0.25 0.25 0.27 1"/>
    <material name="gripper_black" rgba="0.12 0.12 0.13 1"/>
    <material name="jaw_metal" rgba="0.7 0.72 0.75 1"/>
  </asset>

  <worldbody>
    <!-- base_link: the mounting face. Every moving body has gravcomp: the drives hold the arm. -->
    <body name="base_link" childclass="ra605">
      <inertial pos="0.001 -0.004 0.1185" mass="6" diaginertia="0.0527265 0.0505565 0.047114"/>
      <geom class="visual" type="cylinder" fromto="0.001 -0.004 0 0.001 -0.004 0.237" size="0.106" material="arm_white"/>
      <geom class="collision" name="base_link_collision_0" type="cylinder" fromto="0.001 -0.004 0 0.001 -0.004 0.237" size="0.106"/>
      <!-- the HIWIN controller's Base frame -->
      <site name="base" pos="0 0 0.375"/>
      <body name="link_1" pos="0 0 0.375" gravcomp="1">
        <inertial pos="0 0.0075 -0.039" mass="5.5" diaginertia="0.03802746 0.03611667 0.03294546"/>
        <joint name="joint_1" class="size1" axis="0 0 1" range="-2.8797933 2.8797933"/>
        <geom class="visual" type="capsule" fromto="0 0.005 -0.06 0 0.005 -0.02" size="0.085" material="arm_white"/>
        <geom class="visual" type="capsule" fromto="-0.025 0.03 0 0.025 0.03 0" size="0.067" material="arm_white"/>
        <geom class="collision" name="link_1_collision_0" type="capsule" fromto="0 0.005 -0.06 0 0.005 -0.02" size="0.085"/>
        <geom class="collision" name="link_1_collision_1" type="capsule" fromto="-0.025 0.03 0 0.025 0.03 0" size="0.067"/>
        <body name="link_2" pos="0 0.03 0" gravcomp="1">
          <inertial pos="-0.01 -0.002 0.1645" mass="6" diaginertia="0.1203485 0.1341805 0.034568"/>
          <joint name="joint_2" class="size1" axis="1 0 0" range="-2.1816616 1.4835299"/>
          <geom class="visual" type="capsule" fromto="-0.01 0 0 -0.01 0 0.34" size="0.07" material="arm_white"/>
          <geom class="visual" type="capsule" fromto="-0.05 0 0 0.03 0 0" size="0.07" material="arm_white"/>
          <geom class="visual" type="capsule" fromto="-0.05 0 0.34 0.03 0 0.34" size="0.059" material="arm_white"/>
          <geom class="collision" name="link_2_collision_0" type="capsule" fromto="-0.01 0 0 -0.01 0 0.34" size="0.07"/>
          <geom class="collision" name="link_2_collision_1" type="capsule" fromto="-0.05 0 0 0.03 0 0" size="0.07"/>
          <geom class="collision" name="link_2_collision_2" type="capsule" fromto="-0.05 0 0.34 0.03 0 0.34" size="0.059"/>
          <body name="link_3" pos="0 0 0.34" gravcomp="1">
            <inertial pos="0 0.002 0.02" mass="3" diaginertia="0.013364 0.0085 0.012064"/>
            <joint name="joint_3" class="size2" axis="1 0 0" range="-0.9599311 3.2288591"/>
            <geom class="visual" type="capsule" fromto="0 -0.03 0.02 0 0.034 0.02" size="0.06" material="arm_white"/>
            <geom class="collision" name="link_3_collision_0" type="capsule" fromto="0 -0.03 0.02 0 0.034 0.02" size="0.06"/>
            <body name="link_4" pos="0 0 0.04" gravcomp="1">
              <inertial pos="0 0.23725 0" mass="2.5" diaginertia="0.01927818 0.005296875 0.0199813"/>
              <joint name="joint_4" class="size3" axis="0 1 0" range="-3.3161256 3.3161256"/>
              <geom class="visual" type="capsule" fromto="0 0.147 0 0 0.3 0" size="0.0525" material="arm_white"/>
              <geom class="collision" name="link_4_collision_0" type="capsule" fromto="0 0.147 0 0 0.3 0" size="0.0525"/>
              <body name="link_5" pos="0 0.338 0" gravcomp="1">
                <inertial pos="0 0.01625 0" mass="1" diaginertia="0.001588021 0.0008536667 0.001375021"/>
                <joint name="joint_5" class="size3" axis="1 0 0" range="-2.0071286 2.0071286"/>
                <geom class="visual" type="capsule" fromto="0 0 0 0 0.0325 0" size="0.04" material="arm_grey"/>
                <geom class="collision" name="link_5_collision_0" type="capsule" fromto="0 0 0 0 0.0325 0" size="0.04"/>
                <body name="link_6" pos="0 0.0865 0" gravcomp="1">
                  <inertial pos="0 -0.008 0" mass="0.3" diaginertia="0.0001153 0.0002178 0.0001153"/>
                  <joint name="joint_6" class="size4" axis="0 1 0" range="-6.2831853 6.2831853"/>
                  <geom class="visual" type="cylinder" fromto="0 -0.016 0 0 0 0" size="0.033" material="flange_dark"/>
                  <geom class="collision" name="link_6_collision_0" type="box" pos="0 -0.008 0" size="0.033 0.008 0.033"/>
                  <!-- flange: link_6's origin; tool0: HIWIN's tool frame, the flange turned
                       rpy (-pi/2, -pi/2, 0), z the approach; tcp: tool0 moved tcp_offset along z
                       (80 mm here, the stock jaw tips; twin.description.robot_spec takes others) -->
                  <site name="flange"/>
                  <site name="tool0" quat="0.5 -0.5 -0.5 -0.5"/>
                  <site name="tcp" pos="0 0.08 0" quat="0.5 -0.5 -0.5 -0.5"/>
                  <body name="xeg32" gravcomp="1">
                    <inertial pos="0.0207 0.04075 -0.0075" mass="0.8" diaginertia="0.0005964167 0.000880224 0.001169441"/>
                    <geom class="visual" type="cylinder" fromto="0 0 0 0 0.016 0" size="0.0315" material="gripper_black"/>
                    <geom class="visual" type="box" pos="0.005075 0.04875 0" size="0.067825 0.03275 0.0165" material="gripper_black"/>
                    <geom class="collision" name="xeg32_collision_0" type="box" pos="0 0.008 0" size="0.0315 0.008 0.0315"/>
                    <geom class="collision" name="xeg32_collision_1" type="box" pos="0.005075 0.04875 0" size="0.067825 0.03275 0.0165"/>
                    <!-- the jaw plates: 27.5 x 7 x 19 mm, 1 mm apart when closed -->
                    <body name="jaw_left_link" pos="0.0005 0 0" gravcomp="1">
                      <inertial pos="0.01375 0.0797 0" mass="0.03" diaginertia="1.025e-06 2.793125e-06 2.013125e-06"/>
                      <joint name="jaw_left" class="jaw" axis="1 0 0"/>
                      <geom class="visual" type="box" pos="0.01375 0.0797 0" size="0.01375 0.0035 0.0095" material="jaw_metal"/>
                      <geom class="jaw_pad" name="jaw_left_link_collision_0" type="box" pos="0.01375 0.0797 0" size="0.01375 0.0035 0.0095"/>
                    </body>
                    <body name="jaw_right_link" pos="-0.0005 0 0" gravcomp="1">
                      <inertial pos="-0.01375 0.0797 0" mass="0.03" diaginertia="1.025e-06 2.793125e-06 2.013125e-06"/>
                      <joint name="jaw_right" class="jaw" axis="-1 0 0"/>
                      <geom class="visual" type="box" pos="-0.01375 0.0797 0" size="0.01375 0.0035 0.0095" material="jaw_metal"/>
                      <geom class="jaw_pad" name="jaw_right_link_collision_0" type="box" pos="-0.01375 0.0797 0" size="0.01375 0.0035 0.0095"/>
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

  <contact>
    <!-- the turret sits in the base; MuJoCo does not filter a world-welded parent -->
    <exclude body1="base_link" body2="link_1"/>
  </contact>

  <tendon>
    <fixed name="jaw_opening">
      <joint joint="jaw_left" coef="0.5"/>
      <joint joint="jaw_right" coef="0.5"/>
    </fixed>
  </tendon>

  <equality>
    <joint name="jaws_together" joint1="jaw_left" joint2="jaw_right" polycoef="0 1 0 0 0" solref="0.005 1" solimp="0.95 0.99 0.001"/>
  </equality>

  <actuator>
    <position class="size1" name="joint_1" joint="joint_1"/>
    <position class="size1" name="joint_2" joint="joint_2"/>
    <position class="size2" name="joint_3" joint="joint_3"/>
    <position class="size3" name="joint_4" joint="joint_4"/>
    <position class="size3" name="joint_5" joint="joint_5"/>
    <position class="size4" name="joint_6" joint="joint_6"/>
    <!-- ctrl: the opening of each jaw (m). The tendon is the mean opening, so a tendon force F
         squeezes each jaw with F/2: the force range is twice the grip force (60 N per jaw). -->
    <position class="ra605" name="gripper" tendon="jaw_opening" kp="20000" ctrlrange="0 0.016" forcerange="-120 120"/>
  </actuator>

  <keyframe>
    <!-- J5 at -90 deg: -pi/2 written in full, so the key is exact -->
    <key name="home" qpos="0 0 0 0 -1.5707963267948966 0 0.016 0.016" ctrl="0 0 0 0 -1.5707963267948966 0 0.016"/>
  </keyframe>
</mujoco>
