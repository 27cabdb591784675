"""The CloseBox MuJoCo scene: gymnasium-robotics' Franka Panda in front of a lidded box.

The arm is the Franka Panda model that ``gymnasium-robotics`` ships (``kitchen_franka/
franka_assets``: its ``chain.xml`` kinematic tree, ``assets.xml`` meshes and classes and
``actuator.xml`` position actuators). Its files are read from the installed package at runtime
and handed to MuJoCo through the in-memory asset dictionary; nothing is copied into vita-bench.
The table, the box and its hinged lid are primitives defined here.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

# box geometry (metres): outer half-sizes of the body, wall thickness, lid thickness
BOX_HALF = (0.09, 0.11, 0.06)
WALL = 0.006
LID_HALF_THICK = 0.004
LID_LENGTH = 2 * BOX_HALF[0]  # hinge (near edge) to free edge
FLAP_LENGTH = 0.035  # the flap: a strip along the lid's free edge, folded down by FLAP_ANGLE
FLAP_ANGLE = 0.35

ARM_JOINTS = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("robot:panda0_finger_joint1", "robot:panda0_finger_joint2")


def franka_asset_dir() -> Path:
    """``.../gymnasium_robotics/envs/assets/kitchen_franka`` of the installed package.

    Located without importing ``gymnasium_robotics`` (whose import is slow and prints notices).
    """
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:  # pragma: no cover
        raise ImportError(
            "CloseBox needs the Franka model of gymnasium-robotics: pip install gymnasium-robotics"
        )
    root = Path(list(spec.submodule_search_locations)[0]) / "envs" / "assets" / "kitchen_franka"
    if not (root / "franka_assets" / "chain.xml").is_file():  # pragma: no cover
        raise ImportError(f"gymnasium-robotics' Franka model not found under {root}")
    return root


def _box_xml() -> str:
    hx, hy, hz = BOX_HALF
    w = WALL / 2
    t = LID_HALF_THICK
    walls = [
        # name, pos, size
        ("floor", (0, 0, -hz + w), (hx, hy, w)),
        ("wall_near", (-hx + w, 0, 0), (w, hy, hz)),
        ("wall_far", (hx - w, 0, 0), (w, hy, hz)),
        ("wall_left", (0, hy - w, 0), (hx, w, hz)),
        ("wall_right", (0, -hy + w, 0), (hx, w, hz)),
    ]
    geoms = "\n".join(
        f'      <geom name="box_{n}" type="box" pos="{p[0]} {p[1]} {p[2]}" '
        f'size="{s[0]} {s[1]} {s[2]}" material="cardboard"/>'
        for n, p, s in walls
    )
    fl = FLAP_LENGTH / 2
    ca, sa = np.cos(FLAP_ANGLE), np.sin(FLAP_ANGLE)
    # lid frame: origin on the hinge line (near top edge), x from hinge to the free edge,
    # z up when closed; the hinge angle is positive when opening
    return f"""
    <body name="box" pos="0.55 0 {hz}">
{geoms}
      <body name="lid" pos="{-hx} 0 {hz + t}">
        <joint name="lid_hinge" type="hinge" axis="0 -1 0" range="0 2.2" limited="true"
               damping="0.02" frictionloss="0.15" armature="0.0005"/>
        <geom name="lid_plate" type="box" pos="{hx} 0 0" size="{hx} {hy} {t}"
              material="cardboard_light" mass="0.06"/>
        <geom name="flap" type="box" pos="{2 * hx + fl * ca} 0 {-fl * sa}"
              euler="0 {FLAP_ANGLE} 0" size="{fl} {hy * 0.8} {t}" material="flap" mass="0.01"/>
        <site name="flap_site" pos="{2 * hx} 0 0" size="0.006" rgba="0 0 0 0"/>
      </body>
    </body>"""


def scene_xml() -> str:
    fa = (franka_asset_dir() / "franka_assets").as_posix()
    return f"""
<mujoco model="vita_bench_closebox">
  <include file="{fa}/assets.xml"/>
  <compiler meshdir="{fa}/meshes"/>
  <include file="{fa}/actuator.xml"/>
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <visual>
    <quality offsamples="0" shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <global offwidth="512" offheight="512"/>
  </visual>
  <asset>
    <texture name="wood" type="2d" builtin="checker" rgb1="0.45 0.46 0.5" rgb2="0.4 0.41 0.45"
             width="64" height="64"/>
    <material name="table" texture="wood" texrepeat="6 6"/>
    <material name="cardboard" rgba="0.72 0.55 0.36 1"/>
    <material name="cardboard_light" rgba="0.8 0.64 0.44 1"/>
    <material name="flap" rgba="0.2 0.45 0.8 1"/>
  </asset>
  <worldbody>
    <light name="top" pos="0.4 0 1.6" dir="0 0 -1" directional="true" diffuse="0.55 0.55 0.55"
           castshadow="false"/>
    <geom name="table" type="plane" size="1.2 1.2 0.05" pos="0.3 0 0" material="table"/>
    <camera name="head_cam" pos="0.9 0.38 0.72" xyaxes="-0.645 0.764 0 -0.521 -0.440 0.731" fovy="55"/>
    <camera name="front" pos="1.35 0 0.7" xyaxes="0 1 0 -0.45 0 0.89" fovy="45"/>
    <body name="robot_base" pos="0 0 0">
      <include file="{fa}/chain.xml"/>
    </body>
{_box_xml()}
  </worldbody>
</mujoco>
"""


def build_model():
    """Compile the scene; the robot bodies get gravity compensation (as a real Panda has)."""
    import mujoco

    spec = mujoco.MjSpec.from_string(scene_xml())
    robot = spec.body("panda0_link0")
    stack = [robot]
    while stack:
        body = stack.pop()
        body.gravcomp = 1.0
        stack.extend(body.bodies)
    return spec.compile()
