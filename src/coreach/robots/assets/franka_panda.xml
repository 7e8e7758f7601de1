<mujoco model="franka_panda">
<!-- Franka Emika Panda, written by coreach from the published kinematic parameters
     (modified DH, Franka Control Interface documentation: a, d, alpha per joint; flange
     d = 0.107 m), joint limits and capsule collision geometry. Speed limits [rad/s]
     2.175 (joints 1-4), 2.61 (5-7) and torque limits 87 / 12 N m are in <custom>. -->
<custom><numeric name="qd_max" data="2.175 2.175 2.175 2.175 2.61 2.61 2.61"/><numeric name="torque_limits" data="87 87 87 87 12 12 12"/></custom>
<compiler angle="radian" autolimits="true"/>
<worldbody>
<body name="link0">
<geom name="link0_col" type="capsule" fromto="0 0 0.03 0 0 0.12" size="0.07"/>
<body name="link1" pos="0 -0 0.333" quat="1 0 0 0">
<inertial pos="0 0 -0.095" mass="4.97" diaginertia="0.020201 0.020201 0.0104991"/>
<joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
<geom name="link1_col" type="capsule" fromto="0 0 -0.19 0 0 0" size="0.065" rgba="0.9 0.9 0.9 1"/>
<body name="link2" pos="0 -0 0" quat="0.707107 -0.707107 0 0">
<inertial pos="0 -0.158 0" mass="0.65" diaginertia="0.00609543 0.00609543 0.00137313"/>
<joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
<geom name="link2_col" type="capsule" fromto="0 0 0 0 -0.316 0" size="0.065" rgba="0.9 0.9 0.9 1"/>
<body name="link3" pos="0 -0.316 1.93494e-17" quat="0.707107 0.707107 0 0">
<inertial pos="0.04125 0 -0.05" mass="3.23" diaginertia="0.00743068 0.00743068 0.005814"/>
<joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
<geom name="link3_col" type="capsule" fromto="0 0 -0.1 0.0825 0 0" size="0.06" rgba="0.9 0.9 0.9 1"/>
<body name="link4" pos="0.0825 0 0" quat="0.707107 0.707107 0 0">
<inertial pos="-0.04125 0.192 0" mass="3.59" diaginertia="0.0493811 0.0493811 0.006462"/>
<joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
<geom name="link4_col" type="capsule" fromto="0 0 0 -0.0825 0.384 0" size="0.06" rgba="0.9 0.9 0.9 1"/>
<body name="link5" pos="-0.0825 0.384 2.35132e-17" quat="0.707107 -0.707107 0 0">
<inertial pos="0 0 -0.13" mass="1.23" diaginertia="0.00785919 0.00785919 0.00186038"/>
<joint name="joint5" axis="0 0 1" range="-2.8973 2.8973"/>
<geom name="link5_col" type="capsule" fromto="0 0 -0.26 0 0 0" size="0.055" rgba="0.9 0.9 0.9 1"/>
<body name="link6" pos="0 0 0" quat="0.707107 0.707107 0 0">
<inertial pos="0.044 0 0" mass="1.67" diaginertia="0.00212146 0.00212146 0.0020875"/>
<joint name="joint6" axis="0 0 1" range="-0.0175 3.7525"/>
<geom name="link6_col" type="capsule" fromto="0 0 0 0.088 0 0" size="0.05" rgba="0.9 0.9 0.9 1"/>
<body name="link7" pos="0.088 0 0" quat="0.707107 0.707107 0 0">
<inertial pos="0 0 0.0285" mass="0.74" diaginertia="0.00189465 0.00189465 0.00074925"/>
<joint name="joint7" axis="0 0 1" range="-2.8973 2.8973"/>
<geom name="link7_col" type="capsule" fromto="0 0 -0.05 0 0 0.107" size="0.045" rgba="0.9 0.9 0.9 1"/>
<site name="flange" pos="0 0 0.107" quat="1 0 0 0" size="0.01"/>
</body></body></body></body></body></body></body>
</body></worldbody></mujoco>