"""Description files shared by the tests of coreach.robots.description and its parts: the worked
URDF example of docs/robots.md and a two-link MJCF with a gripper finger below its tip."""

from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "urdf_arm"
URDF = EXAMPLE / "six_dof_arm.urdf"

MJCF_TWO_LINK = """<mujoco><worldbody>
<body name="base"><geom type="cylinder" size="0.05 0.05"/>
 <body name="l1" pos="0 0 0.1"><joint name="a" axis="0 0 1" range="-2 2"/>
  <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.03"/>
  <body name="l2" pos="0 0 0.3"><joint name="b" axis="0 1 0" {range_b}/>
   <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
   <site name="tip" pos="0.3 0 0"/>
   <body name="finger" pos="0.3 0 0"><joint name="g" type="slide" axis="1 0 0" range="0 0.01"/>
    <geom type="box" size="0.01 0.01 0.01"/></body>
  </body></body></body>
<body name="elsewhere" pos="1 0 0"><geom type="sphere" size="0.05"/></body>
</worldbody></mujoco>"""
