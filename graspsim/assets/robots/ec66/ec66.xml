<!--
  An Elite EC66-like 6-DoF arm, authored for graspsim from the EC66 kinematics (Elite-Robots/ROS URDF):
  d1 0.096, a2 0.418, a3 0.398, d4 0.122, d5 0.098, d6 0.089 m; J3 limited to +-160 deg, the others +-360 deg;
  effort 150 N m on J1-J3 and 28 N m on J4-J6.

  Zero configuration: the arm points straight up.  J1 turns about the base z axis; J2, J3 and J4 turn about
  y, so at J1 = 0 the arm reaches along +x; J5 about z; J6 about y; the site "flange" has its +z axis along
  J6 (the tool's approach direction).  The lateral offsets along the parallel J2/J3/J4 axes add up to d4
  (0.135 - 0.125 + 0.112 = 0.122); they put the upper arm and the forearm side by side like the real arm, so
  the elbow can fold.

  Masses add up to about 17 kg (Elite quotes 17.5 kg).  Collision geoms are capsules and cylinders
  (group 3); the arm's bodies carry gravcomp="1", the robot controller's gravity compensation.
-->
<mujoco model="ec66">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="ec66">
      <geom contype="1" conaffinity="1" group="2" rgba="0.85 0.86 0.88 1"/>
      <joint axis="0 1 0" range="-6.2832 6.2832"/>
      <position ctrlrange="-6.2832 6.2832"/>
      <default class="large_joint">
        <!-- harmonic drives: reflected rotor inertia (armature) dominates the link inertia -->
        <joint armature="0.5" damping="2"/>
        <!-- kp 3000 N m/rad holds a 1 kg payload to well under a millimetre at the tool; kv damps it -->
        <position kp="3000" kv="150" forcerange="-150 150"/>
      </default>
      <default class="small_joint">
        <joint armature="0.1" damping="0.5"/>
        <position kp="600" kv="25" forcerange="-28 28"/>
      </default>
      <default class="accent">
        <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.15 0.35 0.7 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="ec66">
      <geom name="base" type="cylinder" size="0.075 0.045" pos="0 0 0.045" mass="2.0"/>
      <body name="shoulder" pos="0 0 0.096" gravcomp="1">
        <joint name="joint1" class="large_joint" axis="0 0 1"/>
        <geom name="shoulder" type="cylinder" fromto="0 0 -0.045 0 0 0.03" size="0.062" mass="3.0"/>
        <geom class="accent" type="cylinder" fromto="0 0 -0.02 0 0 -0.005" size="0.0625"/>
        <body name="upper_arm" pos="0 0.135 0" gravcomp="1">
          <joint name="joint2" class="large_joint"/>
          <geom name="shoulder_housing" type="cylinder" fromto="0 -0.065 0 0 0.06 0" size="0.062" mass="1.5"/>
          <geom name="upper_arm" type="capsule" fromto="0 0 0.07 0 0 0.35" size="0.046" mass="3.0"/>
          <geom name="elbow_housing" type="cylinder" fromto="0 -0.005 0.418 0 0.06 0.418" size="0.052" mass="0.6"/>
          <body name="forearm" pos="0 -0.125 0.418" gravcomp="1">
            <joint name="joint3" class="large_joint" range="-2.7925 2.7925"/>
            <geom name="elbow" type="cylinder" fromto="0 -0.05 0 0 0.06 0" size="0.05" mass="0.8"/>
            <geom name="forearm" type="capsule" fromto="0 0 0.06 0 0 0.34" size="0.038" mass="1.8"/>
            <geom class="accent" type="cylinder" fromto="0 0.06 0 0 0.062 0" size="0.04"/>
            <body name="wrist1" pos="0 0.112 0.398" gravcomp="1">
              <joint name="joint4" class="small_joint"/>
              <geom name="wrist1" type="cylinder" fromto="0 -0.055 0 0 0.045 0" size="0.045" mass="1.2"/>
              <body name="wrist2" pos="0 0 0.098" gravcomp="1">
                <joint name="joint5" class="small_joint" axis="0 0 1"/>
                <geom name="wrist2" type="cylinder" fromto="0 0 -0.05 0 0 0.045" size="0.045" mass="1.2"/>
                <body name="wrist3" gravcomp="1">
                  <joint name="joint6" class="small_joint"/>
                  <geom name="wrist3" type="cylinder" fromto="0 0.045 0 0 0.085 0" size="0.04" mass="0.4"/>
                  <geom class="accent" type="cylinder" fromto="0 0.085 0 0 0.089 0" size="0.032"/>
                  <site name="flange" pos="0 0.089 0" quat="0.70710678 -0.70710678 0 0" size="0.005" group="4"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- the joint housings overlap the base by construction; MuJoCo does not filter parent-child contacts
         when the parent is welded to the world, so the pairs are excluded here -->
    <exclude body1="base" body2="shoulder"/>
    <exclude body1="base" body2="upper_arm"/>
  </contact>

  <actuator>
    <position name="joint1" joint="joint1" class="large_joint"/>
    <position name="joint2" joint="joint2" class="large_joint"/>
    <position name="joint3" joint="joint3" class="large_joint" ctrlrange="-2.7925 2.7925"/>
    <position name="joint4" joint="joint4" class="small_joint"/>
    <position name="joint5" joint="joint5" class="small_joint"/>
    <position name="joint6" joint="joint6" class="small_joint"/>
  </actuator>
</mujoco>
