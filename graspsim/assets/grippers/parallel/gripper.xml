<!--
  A Robotiq 2F-85-like parallel-jaw gripper, authored for graspsim.

  Frame: the body "gripper" sits on the arm's flange; its +z axis points from the flange towards the
  fingertips (the approach direction) and the jaws close along its x axis.  The site "tcp" lies between the
  pad centres, so a grasp pose is a pose of this site.

  Fingers are two slide joints coupled by a joint equality (the 2F-85's linkage keeps both jaws symmetric);
  joint value q is each jaw's travel from the centre line, so the opening between the pads is 2q, 0 to 85 mm.

  Grip force: the force EACH jaw presses on the object with, as Robotiq's 2F-85 specification gives it
  (20-235 N).  An object squeezed by both jaws feels that force from either side.  The drive acts on the
  fixed tendon "opening" (q_left + q_right): a tendon force f pushes each jaw with f, so the actuator's force
  range is the per-jaw grip force (the Python builder rewrites it from ExecutionConfig.grip_force_n) and the
  coupling carries no load in a symmetric squeeze.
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
        <!--
          armature and damping slow the jaw enough for a 2 ms step with a stiff position servo; the closed stop
          is as stiff as the pads (the squeeze drive pushes each jaw against it with the grip force when the
          jaws close on nothing, and the default soft limit let them pass 6 mm through each other)
        -->
        <joint type="slide" range="0 0.0425" armature="0.05" damping="4" solreflimit="0.004 1"
               solimplimit="0.95 0.99 0.001"/>
      </default>
      <default class="pad">
        <!--
          friction 0.7 / torsional 0.005 / rolling 0.0001: the silicone pads of mujoco_menagerie's Robotiq
          2F-85 model (robotiq_2f85/2f85.xml: pad boxes of friction 0.7 and 0.6, torsional left at MuJoCo's
          default 0.005).  Menagerie gives its pads priority 1, so the pad's figure always wins; graspsim drops
          it: MuJoCo then takes the larger of the two geoms' frictions, so an object whose per-attempt draw is
          above 0.7 grips with its own figure and a slippery one with the rubber's 0.7.  (An explicit <pair>
          per pad and object would be needed for any other rule, and the per-attempt draw would have to be
          written into every pair; max is MuJoCo's own model of two surfaces.)
          condim 4 adds torsional friction; a heavy object held far from its centre of mass still turns.
          solref 0.004 (2x the 2 ms step, the smallest stable time constant) and solimp 0.95/0.99 with a
          1 mm width make the pad stiff, so the object does not sink into it and slowly creep out.
        -->
        <geom type="box" size="0.0025 0.011 0.0095" friction="0.7 0.005 0.0001" condim="4"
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

  <tendon>
    <!-- the opening between the pads: both jaws' travel -->
    <fixed name="opening">
      <joint joint="left_jaw" coef="1"/>
      <joint joint="right_jaw" coef="1"/>
    </fixed>
  </tendon>

  <actuator>
    <!--
      Position servo on the opening (ctrl = the opening, m).  While closing, graspsim.control.phases.CloseJaws
      ramps the target at the configured closing speed, so the jaws close at that speed in the physics; once
      they stall it sets the target to the lowest value of ctrlrange, beyond closed, where kp x (opening -
      target) exceeds the force range at every opening: the drive then pushes each jaw with exactly the grip
      force, whatever the object's width (a constant-force squeeze).  The builder sets that lower bound to
      -2 x grip force / kp.  kv damps the free motion.
    -->
    <position name="jaw" tendon="opening" ctrlrange="-0.04 0.085" kp="4000" kv="40" forcerange="-40 40"/>
  </actuator>
</mujoco>
