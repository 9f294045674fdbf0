<!--
  A Robotiq 2F-85-like parallel-jaw gripper, authored for graspsim.

  Frame: the body "gripper" sits on the arm's flange; its +z axis points from the flange towards the
  fingertips (the approach direction) and the jaws close along its x axis.  The site "tcp" lies between the
  pad centres, so a grasp pose is a pose of this site.

  Fingers are two slide joints coupled by a joint equality (the 2F-85's linkage keeps both jaws symmetric);
  joint value q is each jaw's travel from the centre line, so the opening between the pads is 2q, 0 to 85 mm.
  One position actuator drives the left jaw; its force range is the grip force (the Python builder rewrites
  it from ExecutionConfig.grip_force_n), so commanding q = 0 squeezes an object with exactly that force once
  the jaws stall on it.
-->
<mujoco model="parallel_gripper">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="gripper">
      <geom contype="1" conaffinity="1" group="2" rgba="0.2 0.2 0.22 1"/>
      <default class="gripper_visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="jaw">
        <!-- armature and damping slow the jaw enough for a 2 ms step with a stiff position servo -->
        <joint type="slide" range="0 0.0425" armature="0.05" damping="4"/>
      </default>
      <default class="pad">
        <!--
          friction 1.2: rubber-like pads; with priority 1 the pad's friction wins over the object's.
          condim 4 adds torsional friction so a held object does not spin about the jaw axis.
          solref 0.004 (2x the 2 ms step, the smallest stable time constant) and solimp 0.95/0.99 with a
          1 mm width make the pad stiff, so the object does not sink into it and slowly creep out.
        -->
        <geom type="box" size="0.0025 0.011 0.0095" friction="1.2 0.02 0.0002" condim="4" priority="1"
              solref="0.004 1" solimp="0.95 0.99 0.001" rgba="0.85 0.45 0.1 1" mass="0.005"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="gripper" childclass="gripper">
      <!-- coupling flange and housing: 0.9 kg in all, like the 2F-85 -->
      <geom name="coupling" type="cylinder" size="0.037 0.02" pos="0 0 0.02" mass="0.25"/>
      <geom name="housing" type="box" size="0.058 0.022 0.03" pos="0 0 0.07" mass="0.55"/>
      <geom class="gripper_visual" type="box" size="0.05 0.024 0.004" pos="0 0 0.098" rgba="0.6 0.6 0.62 1"/>
      <site name="tcp" pos="0 0 0.14" size="0.004" rgba="0 1 0 1" group="4"/>

      <body name="left_jaw" pos="0 0 0.1">
        <joint name="left_jaw" class="jaw" axis="1 0 0"/>
        <geom name="left_finger" type="box" size="0.005 0.011 0.03" pos="0.0100 0 0.0300" mass="0.04"/>
        <geom name="left_pad_upper" class="pad" pos="0.0025 0 0.0305"/>
        <geom name="left_pad_lower" class="pad" pos="0.0025 0 0.0495"/>
      </body>
      <body name="right_jaw" pos="0 0 0.1">
        <joint name="right_jaw" class="jaw" axis="-1 0 0"/>
        <geom name="right_finger" type="box" size="0.005 0.011 0.03" pos="-0.0100 0 0.0300" mass="0.04"/>
        <geom name="right_pad_upper" class="pad" pos="-0.0025 0 0.0305"/>
        <geom name="right_pad_lower" class="pad" pos="-0.0025 0 0.0495"/>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- the closed jaws meet at the centre line: that is not a collision worth solving -->
    <exclude body1="left_jaw" body2="right_jaw"/>
  </contact>

  <equality>
    <!-- the linkage: the right jaw mirrors the left one -->
    <joint name="jaw_coupling" joint1="right_jaw" joint2="left_jaw" polycoef="0 1 0 0 0" solref="0.004 1"/>
  </equality>

  <actuator>
    <!--
      Position servo on the left jaw.  kp 2000 N/m saturates the force range within 1 cm of travel, so the
      squeeze on a stalled object equals the force limit; kv damps the approach.  forcerange is rewritten
      by the builder to the configured grip force.
    -->
    <position name="jaw" joint="left_jaw" ctrlrange="0 0.0425" kp="2000" kv="40" forcerange="-40 40"/>
  </actuator>
</mujoco>
