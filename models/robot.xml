<mujoco model="memoguard_robot">
  <compiler angle="radian"/>

  <option integrator="implicitfast"/>

  <worldbody>
    <body name="robot" pos="0 0 0.1">
      <joint name="robot_root" type="free"/>
      <geom name="chassis" size="0.28 0.22 0.08" pos="-0.04 0 0.02" type="box" rgba="0.85 0.55 0.1 1" mass="18"/>
      <geom name="caster" size="0.04" pos="-0.24 0 -0.06" condim="1" priority="1" friction="0 0 0" rgba="0.3 0.3 0.3 1" mass="0"/>
      <site name="imu" pos="0 0 0.02"/>
      <site name="range_0" size="0.01" pos="0.24 0 0.02" quat="0.707107 0.707107 0 0" rgba="1 0.1 0.1 1"/>
      <site name="range_1" size="0.01" pos="0.24 0 0.02" quat="0.707107 0.612372 0.353553 0" rgba="1 0.1 0.1 1"/>
      <site name="range_2" size="0.01" pos="0.24 0 0.02" quat="0.707107 0.40558 0.579228 0" rgba="1 0.1 0.1 1"/>
      <site name="range_3" size="0.01" pos="0.24 0 0.02" quat="0.707107 0.183013 0.683013 0" rgba="1 0.1 0.1 1"/>
      <site name="range_4" size="0.01" pos="0.24 0 0.02" quat="0.707107 0 0.707107 0" rgba="1 0.1 0.1 1"/>
      <site name="range_5" size="0.01" pos="0.24 0 0.02" quat="0.707107 -0.183013 0.683013 0" rgba="1 0.1 0.1 1"/>
      <site name="range_6" size="0.01" pos="0.24 0 0.02" quat="0.707107 -0.40558 0.579228 0" rgba="1 0.1 0.1 1"/>
      <site name="range_7" size="0.01" pos="0.24 0 0.02" quat="0.707107 -0.612372 0.353553 0" rgba="1 0.1 0.1 1"/>
      <site name="range_8" size="0.01" pos="0.24 0 0.02" quat="0.707107 -0.707107 0 0" rgba="1 0.1 0.1 1"/>
      <body name="wheel_left" pos="0 0.18 0">
        <joint name="wheel_left" armature="0.0048" axis="0 1 0"/>
        <geom name="wheel_left" size="0.1 0.02" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1" mass="0.8"/>
      </body>
      <body name="wheel_right" pos="0 -0.18 0">
        <joint name="wheel_right" armature="0.0048" axis="0 1 0"/>
        <geom name="wheel_right" size="0.1 0.02" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1" mass="0.8"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="motor_left" joint="wheel_left" ctrlrange="-24 24" ctrllimited="true" actlimited="false" gear="40" dyntype="dcmotor" dynprm="0" actearly="true" gaintype="dcmotor" biastype="dcmotor" gainprm="0.25 0.045"/>
    <general name="motor_right" joint="wheel_right" ctrlrange="-24 24" ctrllimited="true" actlimited="false" gear="40" dyntype="dcmotor" dynprm="0" actearly="true" gaintype="dcmotor" biastype="dcmotor" gainprm="0.25 0.045"/>
  </actuator>

  <sensor>
    <jointpos joint="wheel_left" name="encoder_left"/>
    <jointpos joint="wheel_right" name="encoder_right"/>
    <jointvel joint="wheel_left" name="wheelspeed_left"/>
    <jointvel joint="wheel_right" name="wheelspeed_right"/>
    <gyro site="imu" name="gyro"/>
    <rangefinder site="range_0" name="range_0" cutoff="4"/>
    <rangefinder site="range_1" name="range_1" cutoff="4"/>
    <rangefinder site="range_2" name="range_2" cutoff="4"/>
    <rangefinder site="range_3" name="range_3" cutoff="4"/>
    <rangefinder site="range_4" name="range_4" cutoff="4"/>
    <rangefinder site="range_5" name="range_5" cutoff="4"/>
    <rangefinder site="range_6" name="range_6" cutoff="4"/>
    <rangefinder site="range_7" name="range_7" cutoff="4"/>
    <rangefinder site="range_8" name="range_8" cutoff="4"/>
  </sensor>
</mujoco>
