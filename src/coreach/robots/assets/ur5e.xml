<mujoco model="ur5e">
<!-- Universal Robots UR5e, written by coreach from the published DH parameters (d1 0.1625,
     a2 -0.425, a3 -0.3922, d4 0.1333, d5 0.0997, d6 0.0996 m), joint limits (elbow +-pi:
     self-collision) and capsule collision geometry. Speed limits 3.14 rad/s and torque
     limits 150 / 28 N m are in <custom>. -->
<custom><numeric name="qd_max" data="3.14 3.14 3.14 3.14 3.14 3.14"/><numeric name="torque_limits" data="150 150 150 28 28 28"/></custom>
<compiler angle="radian" autolimits="true"/>
<worldbody>
<body name="link0">
<geom name="link0_col" type="cylinder" size="0.075 0.04" pos="0 0 0.04"/>
<body name="link1" pos="0 0 0" quat="1 0 0 0">
<inertial pos="0 0 0.08125" mass="3.761" diaginertia="0.0116611 0.0116611 0.0067698"/>
<joint name="joint1" axis="0 0 1" range="-6.28319 6.28319"/>
<geom name="link1_col" type="capsule" fromto="0 0 0 0 0 0.1625" size="0.06" rgba="0.9 0.9 0.9 1"/>
<body name="link2" pos="0 0 0.1625" quat="0.707107 0.707107 0 0">
<inertial pos="-0.2125 0 0.135" mass="8.058" diaginertia="0.127384 0.127384 0.0121877"/>
<joint name="joint2" axis="0 0 1" range="-6.28319 6.28319"/>
<geom name="link2_col" type="capsule" fromto="0 0 0.135 -0.425 0 0.135" size="0.055" rgba="0.9 0.9 0.9 1"/>
<body name="link3" pos="-0.425 0 0" quat="1 0 0 0">
<inertial pos="-0.1961 0 0.02" mass="2.846" diaginertia="0.037922 0.037922 0.00288157"/>
<joint name="joint3" axis="0 0 1" range="-3.14159 3.14159"/>
<geom name="link3_col" type="capsule" fromto="0 0 0.02 -0.3922 0 0.02" size="0.045" rgba="0.9 0.9 0.9 1"/>
<body name="link4" pos="-0.3922 0 0" quat="1 0 0 0">
<inertial pos="0 0 0.06665" mass="1.37" diaginertia="0.00257661 0.00257661 0.001096"/>
<joint name="joint4" axis="0 0 1" range="-6.28319 6.28319"/>
<geom name="link4_col" type="capsule" fromto="0 0 0 0 0 0.1333" size="0.04" rgba="0.9 0.9 0.9 1"/>
<body name="link5" pos="0 0 0.1333" quat="0.707107 0.707107 0 0">
<inertial pos="0 0 0.04985" mass="1.3" diaginertia="0.00159684 0.00159684 0.00104"/>
<joint name="joint5" axis="0 0 1" range="-6.28319 6.28319"/>
<geom name="link5_col" type="capsule" fromto="0 0 0 0 0 0.0997" size="0.04" rgba="0.9 0.9 0.9 1"/>
<body name="link6" pos="0 0 0.0997" quat="0.707107 -0.707107 0 0">
<inertial pos="0 0 0.0498" mass="0.365" diaginertia="0.000413519 0.000413519 0.000223563"/>
<joint name="joint6" axis="0 0 1" range="-6.28319 6.28319"/>
<geom name="link6_col" type="capsule" fromto="0 0 0 0 0 0.0996" size="0.035" rgba="0.9 0.9 0.9 1"/>
<site name="flange" pos="0 0 0.0996" quat="1 0 0 0" size="0.01"/>
</body></body></body></body></body></body>
</body></worldbody></mujoco>