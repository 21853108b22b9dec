<!--
  The 5-DoF humanoid of paper section VI (Yamaguchi et al., ICRA 2009), the robot of SkyAI's
  humanoid01 benchmark, as specified in ../shared/spec/humanoid.md §2, §3.4 and §6.2.

  Names: bodies Lk_<what> (k = the spec's link number L0..L17), hinge joints Jk_<what> (k = the
  spec's joint number J0..J16), geoms Gk_<what> (one per link Lk), position actuators Ak_<what>
  (actuator k drives joint Jk).  The torso's free joint is "root".  dcob_jax.humanoid.model
  resolves these names to index arrays once, at construction.

  Sign rule (§3.3): every hinge axis is MINUS the ODE axis of the original, so qpos is the ODE
  joint angle and ranges, basis-function centres and PD targets are used unchanged.

  Body frames sit at the link COM with identity orientation (every geom is centred on its body);
  masses are on the geoms and the compiler derives the inertias (uniform density, §2).

  The numbers in <option>, the actuator gains / force range and the contact friction / solref are
  the `paper` preset's defaults; dcob_jax.humanoid.model.load_model overwrites them from a
  HumanoidConfig (kp, kd, torque_limit, integrator, timestep, solver, iterations, friction,
  contact time constant, self-collision).
-->
<mujoco model="dcob_humanoid">
  <compiler angle="radian" inertiafromgeom="true" autolimits="true"/>
  <option timestep="0.0002" gravity="0 0 -9.8" integrator="implicitfast" cone="pyramidal"
          solver="Newton" iterations="10" ls_iterations="10"/>

  <default>
    <geom condim="3" friction="2.0 0.005 0.0001" solref="0.001 1" contype="1" conaffinity="1"/>
    <joint type="hinge" limited="true" solreflimit="0.001 1" damping="0" armature="0"
           frictionloss="0"/>
    <position kp="5.0" kv="1.6" forcelimited="true" forcerange="-2.06 2.06" ctrllimited="false"
              gear="1"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="10 10 0.1" pos="0 0 0"/>

    <body name="L0_torso" pos="0 0 0.242095">
      <freejoint name="root"/>
      <geom name="G0_torso" type="box" size="0.0185 0.052685 0.046575" mass="0.356253"/>

      <body name="L1_head" pos="0.0184 0 0.066275">
        <joint name="J0_neck_yaw" pos="-0.0100 0 -0.0197" axis="0 0 -1" range="-1.5707963267948966 1.5707963267948966"/>
        <geom name="G1_head" type="box" size="0.0205 0.0105 0.0197" mass="0.052400"/>
      </body>

      <!-- left arm -->
      <body name="L2_l_shoulder" pos="0 0.06749 0.031075">
        <joint name="J1_l_shoulder_pitch" pos="0 -0.014805 0" axis="0 -1 0" range="-1.5707963267948966 3.1101767270538954"/>
        <geom name="G2_l_shoulder" type="capsule" size="0.012 0.002805" zaxis="0 1 0" mass="0.008825"/>
        <body name="L3_l_upper_arm" pos="0 0.014805 -0.029750">
          <joint name="J2_l_shoulder_roll" pos="0 0 0.029750" axis="-1 0 0" range="-3.1101767270538954 0.2617993877991494"/>
          <geom name="G3_l_upper_arm" type="capsule" size="0.012 0.01775" mass="0.065151"/>
          <body name="L4_l_forearm" pos="0 0 -0.065885">
            <joint name="J3_l_elbow" pos="0 0 0.036135" axis="0 -1 0" range="-1.5707963267948966 1.5707963267948966"/>
            <geom name="G4_l_forearm" type="capsule" size="0.012 0.024135" mass="0.060673"/>
          </body>
        </body>
      </body>

      <!-- right arm -->
      <body name="L5_r_shoulder" pos="0 -0.06749 0.031075">
        <joint name="J4_r_shoulder_pitch" pos="0 0.014805 0" axis="0 -1 0" range="-1.5707963267948966 3.1101767270538954"/>
        <geom name="G5_r_shoulder" type="capsule" size="0.012 0.002805" zaxis="0 1 0" mass="0.008825"/>
        <body name="L6_r_upper_arm" pos="0 -0.014805 -0.029750">
          <joint name="J5_r_shoulder_roll" pos="0 0 0.029750" axis="-1 0 0" range="-0.2617993877991494 3.1101767270538954"/>
          <geom name="G6_r_upper_arm" type="capsule" size="0.012 0.01775" mass="0.065151"/>
          <body name="L7_r_forearm" pos="0 0 -0.065885">
            <joint name="J6_r_elbow" pos="0 0 0.036135" axis="0 -1 0" range="-1.5707963267948966 1.5707963267948966"/>
            <geom name="G7_r_forearm" type="capsule" size="0.012 0.024135" mass="0.060673"/>
          </body>
        </body>
      </body>

      <!-- left leg -->
      <body name="L8_l_hip" pos="0 0.0282 -0.056190">
        <joint name="J7_l_hip_roll" pos="0 -0.0052 0.021385" axis="-1 0 0" range="-1.5707963267948966 0.3490658503988659"/>
        <geom name="G8_l_hip" type="sphere" size="0.027" mass="0.014519"/>
        <body name="L9_l_thigh" pos="0 0 -0.050380">
          <joint name="J8_l_hip_pitch" pos="0 0 0.028995" axis="0 -1 0" range="-1.5707963267948966 1.5707963267948966"/>
          <geom name="G9_l_thigh" type="capsule" size="0.018575 0.01042" mass="0.110055"/>
          <body name="L10_l_shank" pos="0 0 -0.057735">
            <joint name="J9_l_knee" pos="0 0 0.028740" axis="0 -1 0" range="-2.4504422698000385 0.17453292519943295"/>
            <geom name="G10_l_shank" type="capsule" size="0.018575 0.010165" mass="0.065151"/>
            <body name="L11_l_ankle" pos="0 0 -0.044460">
              <joint name="J10_l_ankle_pitch" pos="0 0 0.015720" axis="0 -1 0" range="-3.141592653589793 3.141592653589793"/>
              <geom name="G11_l_ankle" type="sphere" size="0.027" mass="0.014519"/>
              <body name="L12_l_foot" pos="0 0.0048 -0.019070">
                <joint name="J11_l_ankle_roll" pos="0 -0.0100 0.003350" axis="-1 0 0" range="-3.141592653589793 3.141592653589793"/>
                <geom name="G12_l_foot" type="box" size="0.05 0.0305 0.01426" mass="0.056780"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- right leg -->
      <body name="L13_r_hip" pos="0 -0.0282 -0.056190">
        <joint name="J12_r_hip_roll" pos="0 0.0052 0.021385" axis="-1 0 0" range="-0.3490658503988659 1.5707963267948966"/>
        <geom name="G13_r_hip" type="sphere" size="0.027" mass="0.014519"/>
        <body name="L14_r_thigh" pos="0 0 -0.050380">
          <joint name="J13_r_hip_pitch" pos="0 0 0.028995" axis="0 -1 0" range="-1.5707963267948966 1.5707963267948966"/>
          <geom name="G14_r_thigh" type="capsule" size="0.018575 0.01042" mass="0.110055"/>
          <body name="L15_r_shank" pos="0 0 -0.057735">
            <joint name="J14_r_knee" pos="0 0 0.028740" axis="0 -1 0" range="-2.4504422698000385 0.17453292519943295"/>
            <geom name="G15_r_shank" type="capsule" size="0.018575 0.010165" mass="0.065151"/>
            <body name="L16_r_ankle" pos="0 0 -0.044460">
              <joint name="J15_r_ankle_pitch" pos="0 0 0.015720" axis="0 -1 0" range="-3.141592653589793 3.141592653589793"/>
              <geom name="G16_r_ankle" type="sphere" size="0.027" mass="0.014519"/>
              <body name="L17_r_foot" pos="0 -0.0048 -0.019070">
                <joint name="J16_r_ankle_roll" pos="0 0.0100 0.003350" axis="-1 0 0" range="-3.141592653589793 3.141592653589793"/>
                <geom name="G17_r_foot" type="box" size="0.05 0.0305 0.01426" mass="0.056780"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="A0_neck_yaw" joint="J0_neck_yaw"/>
    <position name="A1_l_shoulder_pitch" joint="J1_l_shoulder_pitch"/>
    <position name="A2_l_shoulder_roll" joint="J2_l_shoulder_roll"/>
    <position name="A3_l_elbow" joint="J3_l_elbow"/>
    <position name="A4_r_shoulder_pitch" joint="J4_r_shoulder_pitch"/>
    <position name="A5_r_shoulder_roll" joint="J5_r_shoulder_roll"/>
    <position name="A6_r_elbow" joint="J6_r_elbow"/>
    <position name="A7_l_hip_roll" joint="J7_l_hip_roll"/>
    <position name="A8_l_hip_pitch" joint="J8_l_hip_pitch"/>
    <position name="A9_l_knee" joint="J9_l_knee"/>
    <position name="A10_l_ankle_pitch" joint="J10_l_ankle_pitch"/>
    <position name="A11_l_ankle_roll" joint="J11_l_ankle_roll"/>
    <position name="A12_r_hip_roll" joint="J12_r_hip_roll"/>
    <position name="A13_r_hip_pitch" joint="J13_r_hip_pitch"/>
    <position name="A14_r_knee" joint="J14_r_knee"/>
    <position name="A15_r_ankle_pitch" joint="J15_r_ankle_pitch"/>
    <position name="A16_r_ankle_roll" joint="J16_r_ankle_roll"/>
  </actuator>
</mujoco>
