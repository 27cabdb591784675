"""MJCF of the AV-ALOHA scene, generated from primitives.

Two 6-DoF ViperX-300s-style manipulators (``left_*`` at -x, ``right_*`` at +x) with parallel
grippers, a 7-DoF camera arm (``middle_*``) carrying the stereo pair ``zed_cam_left`` /
``zed_cam_right``, a table and the front frame.  Kinematics, joint ranges, gains, damping,
masses and physics options follow the AV-ALOHA simulator (the ``gym_av_aloha`` package's MJCF); the
geometry is our own (capsules and boxes), kept coarse so that software rendering is cheap.

Actuators are declared in the order of the 21-D action: left arm (6) + left gripper,
right arm (6) + right gripper, camera arm (7).
"""

from __future__ import annotations

import math

# ----------------------------------------------------------------------------------------------
# Joint tables: (name, axis, range, damping, armature, frictionloss, force limit, kp)
ARM_JOINTS = [
    ("waist", "0 0 1", (-3.14158, 3.14158), 5.76, 0.0, 0.0, 35.0, 43.0),
    ("shoulder", "0 1 0", (-1.5, 1.25664), 20.0, 0.395, 2.0, 144.0, 265.0),
    ("elbow", "0 1 0", (-1.76278, 1.6057), 18.49, 0.383, 1.15, 59.0, 227.0),
    ("forearm_roll", "1 0 0", (-1.57, 1.57), 6.78, 0.14, 0.0, 22.0, 78.0),
    ("wrist_angle", "0 1 0", (-1.8675, 2.23402), 6.28, 0.008, 0.0, 35.0, 37.0),
    ("wrist_rotate", "1 0 0", (-3.14158, 3.14158), 1.2, 0.0, 0.0, 35.0, 10.4),
]
CAM_WRIST_JOINTS = [
    ("wrist_1_joint", "1 0 0", (-1.8675, 2.23402), 6.28, 0.008, 0.0, 35.0, 37.0),
    ("wrist_2_joint", "0 -1 0", (-3.14158, 3.14158), 1.2, 0.0, 0.0, 35.0, 10.4),
    ("wrist_3_joint", "0 0 -1", (-3.14158, 3.14158), 1.2, 0.0, 0.0, 35.0, 10.4),
]
ARM_JOINT_NAMES = [j[0] for j in ARM_JOINTS]
CAM_JOINT_NAMES = ARM_JOINT_NAMES[:4] + [j[0] for j in CAM_WRIST_JOINTS]

GRIPPER_CTRL = (0.002, 0.037)  # closed .. open (finger slide, m)
FINGER_RANGE = (0.0, 0.041)
FINGER_TOUCH_Q = 0.00785  # the two fingertip pads touch each other here (gap = 2 q - 0.0157)
# The fingers of one gripper do not collide with each other in this model (same collision
# bit); a lower joint limit at the touch point reproduces the original behaviour instead.
FINGER_LOWER = FINGER_TOUCH_Q

LEFT_POSE = (0.0, -0.082, 1.06, 0.0, -0.953, 0.0)
RIGHT_POSE = LEFT_POSE
MIDDLE_POSE = (0.0, -0.6, 0.5, 0.0, 0.5, 0.0, 0.0)

# Collision bits: world/objects 1, left arm 2, right arm 4, camera arm 8, 16 for object parts that
# must not collide with the table (saves contacts).  Each arm collides with the world, with bit-16
# parts and with the other arms, never with itself.
NO_TABLE_BIT = 16
_ARM_BITS = {"left": 2, "right": 4, "middle": 8}

ROBOT_GEOM = 'condim="6" friction="1 0.005 0.0005" solref="0.01 1"'
ARM_RGBA = "0.16 0.16 0.18 1"
LINK_RGBA = "0.25 0.25 0.28 1"
FINGER_RGBA = "0.55 0.55 0.58 1"


def _f(*xs: float) -> str:
    return " ".join(f"{x:.6g}" for x in xs)


def _inertial(pos, mass, size):
    """Box-approximated inertia of a link of extent ``size`` (full lengths)."""
    a, b, c = size
    ixx = mass * (b * b + c * c) / 12.0
    iyy = mass * (a * a + c * c) / 12.0
    izz = mass * (a * a + b * b) / 12.0
    return f'<inertial pos="{_f(*pos)}" mass="{mass}" diaginertia="{_f(ixx, iyy, izz)}"/>'


def _joint(prefix, spec):
    name, axis, rng, damping, armature, frictionloss, frc, _kp = spec
    return (
        f'<joint name="{prefix}_{name}" type="hinge" axis="{axis}" range="{_f(*rng)}" '
        f'limited="true" damping="{damping}" armature="{armature}" frictionloss="{frictionloss}" '
        f'actuatorfrcrange="{_f(-frc, frc)}" actuatorfrclimited="true"/>'
    )


def _col(side):
    bit = _ARM_BITS[side]
    aff = 1 | NO_TABLE_BIT | (sum(_ARM_BITS.values()) - bit)
    return f'contype="{bit}" conaffinity="{aff}" {ROBOT_GEOM}'


def _arm_lower(prefix: str, side: str) -> tuple[str, str]:
    """Base .. lower_forearm (shared by manipulators and camera arm); returns (open xml, closer)."""
    c = _col(side)
    j = {s[0]: s for s in ARM_JOINTS}
    xml = f"""
      <geom type="box" pos="-0.05 0 0.035" size="0.1 0.07 0.035" rgba="{ARM_RGBA}" {c}/>
      {_inertial((-0.05, 0, 0.035), 0.969, (0.2, 0.14, 0.07))}
      <site name="{prefix}_base" pos="0 0 0" size="0.005" group="4"/>
      <body name="{prefix}_shoulder_link" pos="0 0 0.079">
        {_joint(prefix, j["waist"])}
        {_inertial((0, 0, 0.02), 0.799, (0.1, 0.1, 0.06))}
        <geom type="cylinder" pos="0 0 0.022" size="0.045 0.026" rgba="{LINK_RGBA}" {c}/>
        <body name="{prefix}_upper_arm_link" pos="0 0 0.04805">
          {_joint(prefix, j["shoulder"])}
          {_inertial((0.03, 0, 0.15), 0.793, (0.06, 0.08, 0.3))}
          <geom type="capsule" fromto="0 0 0.03 0.05955 0 0.3" size="0.033" rgba="{ARM_RGBA}" {c}/>
          <body name="{prefix}_upper_forearm_link" pos="0.05955 0 0.3">
            {_joint(prefix, j["elbow"])}
            {_inertial((0.1, 0, 0), 0.322, (0.2, 0.05, 0.04))}
            <geom type="capsule" fromto="0.02 0 0 0.19 0 0" size="0.024" rgba="{LINK_RGBA}" {c}/>
            <body name="{prefix}_lower_forearm_link" pos="0.2 0 0">
              {_joint(prefix, j["forearm_roll"])}
              {_inertial((0.05, 0, 0), 0.415, (0.1, 0.05, 0.05))}
              <geom type="capsule" fromto="0.01 0 0 0.085 0 0" size="0.024" rgba="{ARM_RGBA}" {c}/>"""
    closer = """
            </body>
          </body>
        </body>
      </body>"""
    return xml, closer


def manipulator_xml(side: str, pos, quat) -> str:
    """One ViperX-style manipulator with its gripper and wrist camera."""
    p = side
    c = _col(side)
    j = {s[0]: s for s in ARM_JOINTS}
    lower, closer = _arm_lower(p, side)
    ctrl_yaw = 1.57 if side == "left" else -1.57
    cq = (math.cos(ctrl_yaw / 2), 0.0, 0.0, math.sin(ctrl_yaw / 2))
    # Finger pads: the inner face of the ``left`` finger sits at y = q - FINGER_TOUCH_Q, so the
    # inner gap is 2 q - 0.0157 (open 5.8 cm).  Pad: x 0.12 .. 0.146 forward of the wrist_rotate
    # axis, 1.2 cm tall centred 5 mm below the gripper mid-plane.  The upper finger is recessed
    # by 2 mm so that objects are held by the pads.
    pad_t = 0.0025
    up_t = 0.004

    def finger(fname, sign):
        # sign +1: slides toward +y (the ``left`` finger), -1: toward -y
        ax = _f(0, sign, 0)
        pad_y = sign * (-FINGER_TOUCH_Q + pad_t)
        up_y = sign * (-FINGER_TOUCH_Q + 0.002 + up_t)
        return f"""
                  <body name="{p}_{fname}_link" pos="0 0 0">
                    <joint name="{p}_{fname}" type="slide" axis="{ax}" range="{_f(FINGER_LOWER, FINGER_RANGE[1])}"
                      limited="true" damping="40" armature="0.243" actuatorfrcrange="-35 35" actuatorfrclimited="true"/>
                    {_inertial((0.1, pad_y, -0.003), 0.0863, (0.09, 0.01, 0.02))}
                    <geom type="box" pos="{_f(0.0875, up_y, -0.002)}" size="{_f(0.0325, up_t, 0.009)}" rgba="{FINGER_RGBA}" {c}/>
                    <geom name="{p}_{fname}" type="box" pos="{_f(0.133, pad_y, -0.005)}" size="{_f(0.013, pad_t, 0.006)}" rgba="{FINGER_RGBA}" {c}/>
                  </body>"""

    return f"""
    <body name="{p}_base_link" pos="{_f(*pos)}" quat="{_f(*quat)}">{lower}
              <body name="{p}_wrist_link" pos="0.1 0 0">
                {_joint(p, j["wrist_angle"])}
                {_inertial((0.035, 0, 0), 0.115, (0.07, 0.05, 0.05))}
                <geom type="capsule" fromto="0.005 0 0 0.05 0 0" size="0.022" rgba="{LINK_RGBA}" {c}/>
                <body name="{p}_gripper_link" pos="0.069744 0 0">
                  {_joint(p, j["wrist_rotate"])}
                  {_inertial((0.03, 0, 0), 0.252, (0.06, 0.06, 0.05))}
                  <geom type="box" pos="0.02 0 0.005" size="0.022 0.028 0.026" rgba="{ARM_RGBA}" {c}/>
                  <geom type="box" pos="0.0525 0 0.0" size="0.0105 0.06 0.016" rgba="{LINK_RGBA}" {c}/>
                  <site name="{p}_gripper_control" pos="0 0 0" quat="{_f(*cq)}" size="0.005" group="4"/>
                  <site name="{p}_gripper" pos="0.13 0 -0.003" size="0.005" group="4"/>
                  <body name="{p}_gripper_base" pos="0.035 0 0" euler="0 1.57 -1.57">
                    {_inertial((0, 0, 0.02), 0.422, (0.12, 0.04, 0.04))}
                    <camera name="wrist_cam_{p}" pos="0 -0.0824748 -0.0095955" euler="2.70526 0 0" fovy="58"/>
                  </body>{finger("left_finger", 1)}{finger("right_finger", -1)}
                </body>
              </body>{closer}
    </body>"""


def camera_arm_xml() -> str:
    p = "middle"
    c = _col("middle")
    j = {s[0]: s for s in CAM_WRIST_JOINTS}
    lower, closer = _arm_lower(p, "middle")
    yaw = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    return f"""
    <body name="middle_base_link" pos="0 -0.513 0.02" quat="{_f(*yaw)}">{lower}
              <body name="middle_wrist_1_link" pos="0.1 0 0" quat="{_f(*yaw)}">
                {_joint(p, j["wrist_1_joint"])}
                {_inertial((0, -0.035, 0), 0.115, (0.05, 0.07, 0.05))}
                <geom type="capsule" fromto="0 -0.005 0 0 -0.05 0" size="0.022" rgba="{LINK_RGBA}" {c}/>
                <body name="middle_wrist_2_link" pos="-0.000161 -0.07 0">
                  {_joint(p, j["wrist_2_joint"])}
                  {_inertial((0, -0.02, 0.012), 0.1, (0.04, 0.04, 0.04))}
                  <geom type="box" pos="0 -0.025 0.012" size="0.018 0.018 0.018" rgba="{ARM_RGBA}" {c}/>
                  <body name="vx300s_7dof_wrist_3_link" pos="0 -0.04125 0.02475" quat="0 1 0 0">
                    {_joint(p, j["wrist_3_joint"])}
                    {_inertial((0, 0, -0.04), 0.22, (0.09, 0.03, 0.03))}
                    <geom type="box" pos="0 0.00119 -0.04325" size="0.0475 0.013 0.0135" rgba="0.1 0.1 0.1 1" {c}/>
                    <site name="middle_zed_camera_center" pos="0 0.00119 -0.04325" size="0.005" group="4"/>
                    <camera name="zed_cam_left" pos="0.03 0.00119 -0.04325" euler="1.5707963 0 3.1415927" fovy="95"/>
                    <camera name="zed_cam_right" pos="-0.03 0.00119 -0.04325" euler="1.5707963 0 3.1415927" fovy="95"/>
                  </body>
                </body>
              </body>{closer}
    </body>"""


def _frame_xml() -> str:
    """Front aluminium frame (collidable) and braces, as boxes."""
    g = 'contype="1" conaffinity="1" rgba="0.7 0.72 0.75 1"'
    parts = []
    for x in (-0.43, 0.43):
        parts.append(f'<geom type="box" pos="{x} -0.36 0.52" size="0.01 0.02 0.5" {g}/>')
    parts.append(f'<geom type="box" pos="0 -0.36 1.03" size="0.44 0.02 0.01" {g}/>')
    parts.append(f'<geom type="box" pos="0 -0.33 1.04" size="0.03 0.02 0.02" {g}/>')
    # 45 degree braces from the front posts back over the table edge
    for x in (-0.43, 0.43, -0.60, 0.60):
        parts.append(
            f'<geom type="box" pos="{x} -0.235 0.13" size="0.01 0.145 0.01" euler="-0.7854 0 0" {g}/>'
        )
    return "\n    ".join(parts)


def scene_xml(objects_xml: str, offscreen: tuple[int, int] = (480, 640), contact_xml: str = "") -> str:
    """The complete MJCF of a task scene; ``objects_xml`` holds the task's bodies."""
    left = manipulator_xml("left", (-0.469, 0.032, 0.02), (1, 0, 0, 0))
    right = manipulator_xml("right", (0.469, 0.032, 0.02), (0, 0, 0, 1))
    cam = camera_arm_xml()
    eq = "\n    ".join(
        f'<joint joint1="{s}_right_finger" joint2="{s}_left_finger" polycoef="0 1 0 0 0" '
        f'solref="0.005 1"/>'
        for s in ("left", "right")
    )
    acts = []
    for side in ("left", "right"):
        for spec in ARM_JOINTS:
            acts.append(
                f'<position name="{side}_{spec[0]}" joint="{side}_{spec[0]}" kp="{spec[7]}" '
                f'ctrlrange="{_f(*spec[2])}" ctrllimited="true"/>'
            )
        acts.append(
            f'<position name="{side}_gripper" joint="{side}_left_finger" kp="2000" kv="124" '
            f'ctrlrange="{_f(*GRIPPER_CTRL)}" ctrllimited="true"/>'
        )
    for spec in ARM_JOINTS[:4] + CAM_WRIST_JOINTS:
        acts.append(
            f'<position name="middle_{spec[0]}" joint="middle_{spec[0]}" kp="{spec[7]}" '
            f'ctrlrange="{_f(*spec[2])}" ctrllimited="true"/>'
        )
    actuators = "\n    ".join(acts)
    h, w = offscreen
    return f"""<mujoco model="av_aloha">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" cone="elliptic" impratio="100" noslip_iterations="3">
    <flag multiccd="enable"/>
  </option>
  <statistic extent="0.6" center="0 0 0.2"/>
  <visual>
    <global offwidth="{w}" offheight="{h}"/>
    <quality shadowsize="0" offsamples="0"/>
    <map znear="0.05"/>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <default>
    <geom friction="1 0.005 0.0001" solref="0.02 1" condim="3"/>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="flat" rgb1="0.55 0.6 0.65" rgb2="0.55 0.6 0.65" width="8" height="8"/>
    <material name="tabletop" rgba="0.45 0.42 0.38 1" specular="0.1"/>
    <material name="floor" rgba="0.3 0.3 0.32 1"/>
  </asset>
  <worldbody>
    <light name="light" directional="true" pos="0 1 1.5" dir="0 0 -1" diffuse="0.7 0.7 0.7"
      ambient="0 0 0" specular="0.2 0.2 0.2" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor" contype="0" conaffinity="0"/>
    <geom name="table" type="box" pos="0 0 -0.1009" size="0.61 0.37 0.1" material="tabletop"
      friction="1 0.005 0.0005" condim="6" solref="0.01 1" contype="1" conaffinity="1"/>
    <geom type="box" pos="0 0 -0.45" size="0.55 0.3 0.25" rgba="0.25 0.22 0.2 1" contype="0" conaffinity="0"/>
    {_frame_xml()}
    <camera name="overhead_cam" pos="0 -0.303794 1.02524" quat="0.976332 0.216277 0 0" fovy="58"/>
    <camera name="worms_eye_cam" pos="0 -0.377167 0.0316055" quat="0.672659 0.739953 0 0" fovy="58"/>
    <camera name="teleoperator_pov" pos="0 -1.354 0.685" xyaxes="1 0 0 0 0.5 0.866" fovy="45"/>
    <camera name="collaborator_pov" pos="0 1.5 0.8" xyaxes="-1 0 0 0 -0.45 0.893" fovy="45"/>
    {left}
    {right}
    {cam}
    {objects_xml}
  </worldbody>
  <contact>
    <exclude body1="left_base_link" body2="left_shoulder_link"/>
    <exclude body1="right_base_link" body2="right_shoulder_link"/>
    <exclude body1="middle_base_link" body2="middle_shoulder_link"/>
    {contact_xml}
  </contact>
  <equality>
    {eq}
  </equality>
  <actuator>
    {actuators}
  </actuator>
</mujoco>
"""
