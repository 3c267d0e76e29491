<!--
  Husarion ROSbot 2.0 PRO as a MuJoCo body: one chassis on a free joint and four driven
  wheels (skid steer), every wheel a hinge with a velocity servo limited in speed and torque.
  Each value comes from Husarion's robot description (github.com/husarion/rosbot_ros,
  rosbot_description/urdf/*.xacro and rosbot_controller/config/diff_drive_controller.yaml);
  docs/physics.md lists every value with its file, and python/tests/test_physics.py pins
  them. Names start with "rosbot": robosync.physics.model copies the body once per robot
  with the robot's name in place of that prefix.
-->
<mujoco model="rosbot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <default class="wheel">
      <!-- continuous joint, damping 0.001, friction 0.001 (wheel.urdf.xacro) -->
      <joint type="hinge" axis="0 1 0" damping="0.001" frictionloss="0.001"/>
      <!-- cylinder r = 0.0425 m, length 0.036 m (half 0.018), axis along y; mu = 1.0 -->
      <geom type="cylinder" size="0.0425 0.018" euler="1.5707963267948966 0 0"
            friction="1.0 0.005 0.0001" condim="3" rgba="0.1 0.1 0.1 1"/>
    </default>
    <default class="motor">
      <!-- a torque motor, |torque| <= 1.5 N m (wheel.urdf.xacro <limit effort>); the wheel
           speed loop (PI, |speed| <= 24 rad/s) is robosync.physics.drive.WheelSpeedLoop -->
      <motor gear="1" ctrlrange="-1.5 1.5"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="0 0 0.05" friction="1.0 0.005 0.0001"
          rgba="0.8 0.8 0.8 1"/>
    <!-- body_link sits wheel_radius above base_link (the floor) (body.urdf.xacro) -->
    <body name="rosbot" pos="0 0 0.0425">
      <freejoint name="rosbot_root"/>
      <inertial pos="0 0 0.02" mass="1.728" diaginertia="0.004162 0.00651 0.008828"/>
      <geom name="rosbot_chassis" type="box" size="0.0985 0.075 0.04" pos="0 0 0.02"
            rgba="0.9 0.9 0.9 1"/>
      <!-- wheels at (±wheelbase/2, ±track/2) = (±0.053, ±0.096) m; mass 0.074 kg -->
      <body name="rosbot_fl_wheel" pos="0.053 0.096 0">
        <inertial pos="0 0 0" mass="0.074" diaginertia="0.000041 0.000067 0.000041"/>
        <joint name="rosbot_fl_wheel_joint" class="wheel"/>
        <geom name="rosbot_fl_wheel" class="wheel"/>
      </body>
      <body name="rosbot_fr_wheel" pos="0.053 -0.096 0">
        <inertial pos="0 0 0" mass="0.074" diaginertia="0.000041 0.000067 0.000041"/>
        <joint name="rosbot_fr_wheel_joint" class="wheel"/>
        <geom name="rosbot_fr_wheel" class="wheel"/>
      </body>
      <body name="rosbot_rl_wheel" pos="-0.053 0.096 0">
        <inertial pos="0 0 0" mass="0.074" diaginertia="0.000041 0.000067 0.000041"/>
        <joint name="rosbot_rl_wheel_joint" class="wheel"/>
        <geom name="rosbot_rl_wheel" class="wheel"/>
      </body>
      <body name="rosbot_rr_wheel" pos="-0.053 -0.096 0">
        <inertial pos="0 0 0" mass="0.074" diaginertia="0.000041 0.000067 0.000041"/>
        <joint name="rosbot_rr_wheel_joint" class="wheel"/>
        <geom name="rosbot_rr_wheel" class="wheel"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="rosbot_fl_motor" class="motor" joint="rosbot_fl_wheel_joint"/>
    <motor name="rosbot_fr_motor" class="motor" joint="rosbot_fr_wheel_joint"/>
    <motor name="rosbot_rl_motor" class="motor" joint="rosbot_rl_wheel_joint"/>
    <motor name="rosbot_rr_motor" class="motor" joint="rosbot_rr_wheel_joint"/>
  </actuator>
</mujoco>
