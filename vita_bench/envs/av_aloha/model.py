"""MJCF of the AV-ALOHA scene, built as an element tree from the tables below.

Two 6-DoF ViperX-300s-style manipulators (``left_*`` at -x, ``right_*`` at +x) with parallel
grippers, a 7-DoF camera arm (``middle_*``) carrying the stereo pair ``zed_cam_left`` /
``zed_cam_right``, a table and the front frame.  Kinematics, joint ranges, gains, damping,
masses and physics options follow the AV-ALOHA simulator (the module docstring of
:mod:`vita_bench.envs.av_aloha` lists them and the deliberate differences); the geometry is our
own (capsules and boxes), kept coarse so that software rendering is cheap.

Actuators are declared in the order of the 21-D action: left arm (6) + left gripper,
right arm (6) + right gripper, camera arm (7).  Numbers are written with six significant digits
(:func:`fmt`); the few that need more are given as strings.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class JointSpec:
    """A hinge joint with its position servo."""

    name: str
    axis: str
    range: tuple[float, float]
    damping: float
    armature: float
    frictionloss: float
    force: float
    """Actuator force limit (N m), symmetric."""
    kp: float
    """Position gain of its actuator."""


ARM_JOINTS = (
    JointSpec("waist", "0 0 1", (-3.14158, 3.14158), 5.76, 0.0, 0.0, 35.0, 43.0),
    JointSpec("shoulder", "0 1 0", (-1.5, 1.25664), 20.0, 0.395, 2.0, 144.0, 265.0),
    JointSpec("elbow", "0 1 0", (-1.76278, 1.6057), 18.49, 0.383, 1.15, 59.0, 227.0),
    JointSpec("forearm_roll", "1 0 0", (-1.57, 1.57), 6.78, 0.14, 0.0, 22.0, 78.0),
    JointSpec("wrist_angle", "0 1 0", (-1.8675, 2.23402), 6.28, 0.008, 0.0, 35.0, 37.0),
    JointSpec("wrist_rotate", "1 0 0", (-3.14158, 3.14158), 1.2, 0.0, 0.0, 35.0, 10.4),
)
CAM_WRIST_JOINTS = (
    JointSpec("wrist_1_joint", "1 0 0", (-1.8675, 2.23402), 6.28, 0.008, 0.0, 35.0, 37.0),
    JointSpec("wrist_2_joint", "0 -1 0", (-3.14158, 3.14158), 1.2, 0.0, 0.0, 35.0, 10.4),
    JointSpec("wrist_3_joint", "0 0 -1", (-3.14158, 3.14158), 1.2, 0.0, 0.0, 35.0, 10.4),
)
CAM_ARM_JOINTS = ARM_JOINTS[:4] + CAM_WRIST_JOINTS
ARM_JOINT_NAMES = [j.name for j in ARM_JOINTS]
CAM_JOINT_NAMES = [j.name for j in CAM_ARM_JOINTS]
_ARM = {j.name: j for j in ARM_JOINTS}
_CAM_WRIST = {j.name: j for j in CAM_WRIST_JOINTS}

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

ARM_RGBA = (0.16, 0.16, 0.18, 1)
LINK_RGBA = (0.25, 0.25, 0.28, 1)
FINGER_RGBA = (0.55, 0.55, 0.58, 1)
ZED_EULER = "1.5707963 0 3.1415927"  # optical axis forward, image up (more digits than fmt keeps)


# -- element helpers ----------------------------------------------------------------------------
def fmt(value) -> str:
    """An MJCF attribute value: strings as given, numbers with six significant digits, sequences
    space-separated."""
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:.6g}"
    return " ".join(fmt(v) for v in value)


def add(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    """A child element; ``None`` attributes are left out."""
    return ET.SubElement(parent, tag, {k: fmt(v) for k, v in attrs.items() if v is not None})


def _inertial(body: ET.Element, pos, mass: float, size) -> None:
    """Box-approximated inertia of a link of extent ``size`` (full lengths)."""
    a, b, c = size
    diag = (mass * (b * b + c * c) / 12.0, mass * (a * a + c * c) / 12.0, mass * (a * a + b * b) / 12.0)
    add(body, "inertial", pos=pos, mass=mass, diaginertia=diag)


def _hinge(body: ET.Element, prefix: str, j: JointSpec) -> None:
    add(body, "joint", name=f"{prefix}_{j.name}", type="hinge", axis=j.axis, range=j.range, limited=True,
        damping=j.damping, armature=j.armature, frictionloss=j.frictionloss,
        actuatorfrcrange=(-j.force, j.force), actuatorfrclimited=True)


def _link(parent: ET.Element, name: str, pos, joint: tuple[str, JointSpec] | None, inertial, **frame) -> ET.Element:
    """A body at ``pos`` (optionally ``quat``/``euler``) with its joint and inertia."""
    body = add(parent, "body", name=name, pos=pos, **frame)
    if joint is not None:
        _hinge(body, *joint)
    _inertial(body, *inertial)
    return body


def _collision(side: str) -> dict:
    """Contact attributes of a robot geom of ``side`` (see the collision bits above)."""
    bit = _ARM_BITS[side]
    return dict(contype=bit, conaffinity=1 | NO_TABLE_BIT | (sum(_ARM_BITS.values()) - bit), condim=6,
                friction="1 0.005 0.0005", solref="0.01 1")


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


# -- robot --------------------------------------------------------------------------------------
def _arm_lower(base: ET.Element, prefix: str) -> ET.Element:
    """Base .. lower forearm (shared by the manipulators and the camera arm); returns the lower
    forearm body, to which the wrist is attached."""
    c = _collision(prefix)
    add(base, "geom", type="box", pos=(-0.05, 0, 0.035), size=(0.1, 0.07, 0.035), rgba=ARM_RGBA, **c)
    _inertial(base, (-0.05, 0, 0.035), 0.969, (0.2, 0.14, 0.07))
    add(base, "site", name=f"{prefix}_base", pos=(0, 0, 0), size=0.005, group=4)
    shoulder = _link(base, f"{prefix}_shoulder_link", (0, 0, 0.079), (prefix, _ARM["waist"]),
                     ((0, 0, 0.02), 0.799, (0.1, 0.1, 0.06)))
    add(shoulder, "geom", type="cylinder", pos=(0, 0, 0.022), size=(0.045, 0.026), rgba=LINK_RGBA, **c)
    upper = _link(shoulder, f"{prefix}_upper_arm_link", (0, 0, 0.04805), (prefix, _ARM["shoulder"]),
                  ((0.03, 0, 0.15), 0.793, (0.06, 0.08, 0.3)))
    add(upper, "geom", type="capsule", fromto=(0, 0, 0.03, 0.05955, 0, 0.3), size=0.033, rgba=ARM_RGBA, **c)
    forearm = _link(upper, f"{prefix}_upper_forearm_link", (0.05955, 0, 0.3), (prefix, _ARM["elbow"]),
                    ((0.1, 0, 0), 0.322, (0.2, 0.05, 0.04)))
    add(forearm, "geom", type="capsule", fromto=(0.02, 0, 0, 0.19, 0, 0), size=0.024, rgba=LINK_RGBA, **c)
    lower = _link(forearm, f"{prefix}_lower_forearm_link", (0.2, 0, 0), (prefix, _ARM["forearm_roll"]),
                  ((0.05, 0, 0), 0.415, (0.1, 0.05, 0.05)))
    add(lower, "geom", type="capsule", fromto=(0.01, 0, 0, 0.085, 0, 0), size=0.024, rgba=ARM_RGBA, **c)
    return lower


def _finger(gripper: ET.Element, side: str, finger: str, sign: int) -> None:
    """One finger; ``sign`` +1 slides toward +y (the ``left`` finger), -1 toward -y.

    The inner face of the ``left`` finger sits at y = q - FINGER_TOUCH_Q, so the inner gap is
    2 q - 0.0157 (open 5.8 cm).  Pad: x 0.12 .. 0.146 forward of the wrist_rotate axis, 1.2 cm
    tall centred 5 mm below the gripper mid-plane.  The upper finger is recessed by 2 mm so that
    objects are held by the pads.
    """
    c = _collision(side)
    pad_t, up_t = 0.0025, 0.004
    pad_y = sign * (-FINGER_TOUCH_Q + pad_t)
    up_y = sign * (-FINGER_TOUCH_Q + 0.002 + up_t)
    body = add(gripper, "body", name=f"{side}_{finger}_link", pos=(0, 0, 0))
    add(body, "joint", name=f"{side}_{finger}", type="slide", axis=(0, sign, 0), range=(FINGER_LOWER, FINGER_RANGE[1]),
        limited=True, damping=40, armature=0.243, actuatorfrcrange=(-35, 35), actuatorfrclimited=True)
    _inertial(body, (0.1, pad_y, -0.003), 0.0863, (0.09, 0.01, 0.02))
    add(body, "geom", type="box", pos=(0.0875, up_y, -0.002), size=(0.0325, up_t, 0.009), rgba=FINGER_RGBA, **c)
    add(body, "geom", name=f"{side}_{finger}", type="box", pos=(0.133, pad_y, -0.005), size=(0.013, pad_t, 0.006),
        rgba=FINGER_RGBA, **c)


def add_manipulator(world: ET.Element, side: str, pos, quat) -> None:
    """One ViperX-style manipulator with its gripper and wrist camera."""
    c = _collision(side)
    base = add(world, "body", name=f"{side}_base_link", pos=pos, quat=quat)
    lower = _arm_lower(base, side)
    wrist = _link(lower, f"{side}_wrist_link", (0.1, 0, 0), (side, _ARM["wrist_angle"]),
                  ((0.035, 0, 0), 0.115, (0.07, 0.05, 0.05)))
    add(wrist, "geom", type="capsule", fromto=(0.005, 0, 0, 0.05, 0, 0), size=0.022, rgba=LINK_RGBA, **c)
    gripper = _link(wrist, f"{side}_gripper_link", (0.069744, 0, 0), (side, _ARM["wrist_rotate"]),
                    ((0.03, 0, 0), 0.252, (0.06, 0.06, 0.05)))
    add(gripper, "geom", type="box", pos=(0.02, 0, 0.005), size=(0.022, 0.028, 0.026), rgba=ARM_RGBA, **c)
    add(gripper, "geom", type="box", pos=(0.0525, 0, 0.0), size=(0.0105, 0.06, 0.016), rgba=LINK_RGBA, **c)
    ctrl_yaw = 1.57 if side == "left" else -1.57
    add(gripper, "site", name=f"{side}_gripper_control", pos=(0, 0, 0), quat=_yaw_quat(ctrl_yaw), size=0.005, group=4)
    add(gripper, "site", name=f"{side}_gripper", pos=(0.13, 0, -0.003), size=0.005, group=4)
    mount = _link(gripper, f"{side}_gripper_base", (0.035, 0, 0), None, ((0, 0, 0.02), 0.422, (0.12, 0.04, 0.04)),
                  euler=(0, 1.57, -1.57))
    add(mount, "camera", name=f"wrist_cam_{side}", pos=(0, -0.0824748, -0.0095955), euler=(2.70526, 0, 0), fovy=58)
    _finger(gripper, side, "left_finger", 1)
    _finger(gripper, side, "right_finger", -1)


def add_camera_arm(world: ET.Element) -> None:
    """The 7-DoF camera arm: the manipulators' lower arm with a 3-joint wrist and the ZED pair."""
    p, c = "middle", _collision("middle")
    yaw = _yaw_quat(math.pi / 2)
    base = add(world, "body", name="middle_base_link", pos=(0, -0.513, 0.02), quat=yaw)
    lower = _arm_lower(base, p)
    w1 = _link(lower, "middle_wrist_1_link", (0.1, 0, 0), (p, _CAM_WRIST["wrist_1_joint"]),
               ((0, -0.035, 0), 0.115, (0.05, 0.07, 0.05)), quat=yaw)
    add(w1, "geom", type="capsule", fromto=(0, -0.005, 0, 0, -0.05, 0), size=0.022, rgba=LINK_RGBA, **c)
    w2 = _link(w1, "middle_wrist_2_link", (-0.000161, -0.07, 0), (p, _CAM_WRIST["wrist_2_joint"]),
               ((0, -0.02, 0.012), 0.1, (0.04, 0.04, 0.04)))
    add(w2, "geom", type="box", pos=(0, -0.025, 0.012), size=(0.018, 0.018, 0.018), rgba=ARM_RGBA, **c)
    w3 = _link(w2, "vx300s_7dof_wrist_3_link", (0, -0.04125, 0.02475), (p, _CAM_WRIST["wrist_3_joint"]),
               ((0, 0, -0.04), 0.22, (0.09, 0.03, 0.03)), quat=(0, 1, 0, 0))
    centre = (0, 0.00119, -0.04325)
    add(w3, "geom", type="box", pos=centre, size=(0.0475, 0.013, 0.0135), rgba=(0.1, 0.1, 0.1, 1), **c)
    add(w3, "site", name="middle_zed_camera_center", pos=centre, size=0.005, group=4)
    for name, x in (("zed_cam_left", 0.03), ("zed_cam_right", -0.03)):
        add(w3, "camera", name=name, pos=(x, *centre[1:]), euler=ZED_EULER, fovy=95)


def _add_frame(world: ET.Element) -> None:
    """Front aluminium frame (collidable) and braces, as boxes."""
    g = dict(contype=1, conaffinity=1, rgba=(0.7, 0.72, 0.75, 1))
    for x in (-0.43, 0.43):  # posts
        add(world, "geom", type="box", pos=(x, -0.36, 0.52), size=(0.01, 0.02, 0.5), **g)
    add(world, "geom", type="box", pos=(0, -0.36, 1.03), size=(0.44, 0.02, 0.01), **g)  # top bar
    add(world, "geom", type="box", pos=(0, -0.33, 1.04), size=(0.03, 0.02, 0.02), **g)  # camera mount
    for x in (-0.43, 0.43, -0.60, 0.60):  # 45 degree braces from the front posts back over the table edge
        add(world, "geom", type="box", pos=(x, -0.235, 0.13), size=(0.01, 0.145, 0.01), euler=(-0.7854, 0, 0), **g)


def _add_actuators(root: ET.Element) -> None:
    act = add(root, "actuator")
    for side in ("left", "right"):
        for j in ARM_JOINTS:
            add(act, "position", name=f"{side}_{j.name}", joint=f"{side}_{j.name}", kp=j.kp, ctrlrange=j.range,
                ctrllimited=True)
        add(act, "position", name=f"{side}_gripper", joint=f"{side}_left_finger", kp=2000, kv=124,
            ctrlrange=GRIPPER_CTRL, ctrllimited=True)
    for j in CAM_ARM_JOINTS:
        add(act, "position", name=f"middle_{j.name}", joint=f"middle_{j.name}", kp=j.kp, ctrlrange=j.range,
            ctrllimited=True)


# -- scene ---------------------------------------------------------------------------------------
def scene(
    add_objects: Callable[[ET.Element], None] | None = None,
    offscreen: tuple[int, int] = (480, 640),
    exclusions: Sequence[tuple[str, str]] = (),
) -> ET.Element:
    """The ``<mujoco>`` element of a task scene: ``add_objects`` adds the task's bodies to the
    world, ``exclusions`` are body pairs whose contacts are switched off."""
    root = ET.Element("mujoco", model="av_aloha")
    add(root, "compiler", angle="radian", autolimits=True)
    option = add(root, "option", timestep=0.002, cone="elliptic", impratio=100, noslip_iterations=3)
    add(option, "flag", multiccd="enable")
    add(root, "statistic", extent=0.6, center=(0, 0, 0.2))
    visual = add(root, "visual")
    h, w = offscreen
    add(visual, "global", offwidth=w, offheight=h)
    add(visual, "quality", shadowsize=0, offsamples=0)
    add(visual, "map", znear=0.05)
    add(visual, "headlight", diffuse=(0.6, 0.6, 0.6), ambient=(0.3, 0.3, 0.3), specular=(0, 0, 0))
    default = add(root, "default")
    add(default, "geom", friction=(1, 0.005, 0.0001), solref=(0.02, 1), condim=3)
    asset = add(root, "asset")
    add(asset, "texture", name="sky", type="skybox", builtin="flat", rgb1=(0.55, 0.6, 0.65), rgb2=(0.55, 0.6, 0.65),
        width=8, height=8)
    add(asset, "material", name="tabletop", rgba=(0.45, 0.42, 0.38, 1), specular=0.1)
    add(asset, "material", name="floor", rgba=(0.3, 0.3, 0.32, 1))

    world = add(root, "worldbody")
    add(world, "light", name="light", directional=True, pos=(0, 1, 1.5), dir=(0, 0, -1), diffuse=(0.7, 0.7, 0.7),
        ambient=(0, 0, 0), specular=(0.2, 0.2, 0.2), castshadow=False)
    add(world, "geom", name="floor", type="plane", pos=(0, 0, -0.75), size=(3, 3, 0.1), material="floor",
        contype=0, conaffinity=0)
    add(world, "geom", name="table", type="box", pos=(0, 0, -0.1009), size=(0.61, 0.37, 0.1), material="tabletop",
        friction=(1, 0.005, 0.0005), condim=6, solref=(0.01, 1), contype=1, conaffinity=1)
    add(world, "geom", type="box", pos=(0, 0, -0.45), size=(0.55, 0.3, 0.25), rgba=(0.25, 0.22, 0.2, 1),
        contype=0, conaffinity=0)
    _add_frame(world)
    add(world, "camera", name="overhead_cam", pos=(0, -0.303794, 1.02524), quat=(0.976332, 0.216277, 0, 0), fovy=58)
    add(world, "camera", name="worms_eye_cam", pos=(0, -0.377167, 0.0316055), quat=(0.672659, 0.739953, 0, 0),
        fovy=58)
    add(world, "camera", name="teleoperator_pov", pos=(0, -1.354, 0.685), xyaxes=(1, 0, 0, 0, 0.5, 0.866), fovy=45)
    add(world, "camera", name="collaborator_pov", pos=(0, 1.5, 0.8), xyaxes=(-1, 0, 0, 0, -0.45, 0.893), fovy=45)
    add_manipulator(world, "left", (-0.469, 0.032, 0.02), (1, 0, 0, 0))
    add_manipulator(world, "right", (0.469, 0.032, 0.02), (0, 0, 0, 1))
    add_camera_arm(world)
    if add_objects is not None:
        add_objects(world)

    contact = add(root, "contact")
    for p in ("left", "right", "middle"):  # a base and the link on top of it always touch
        add(contact, "exclude", body1=f"{p}_base_link", body2=f"{p}_shoulder_link")
    for a, b in exclusions:
        add(contact, "exclude", body1=a, body2=b)
    equality = add(root, "equality")
    for side in ("left", "right"):  # the two fingers of a gripper move together
        add(equality, "joint", joint1=f"{side}_right_finger", joint2=f"{side}_left_finger", polycoef=(0, 1, 0, 0, 0),
            solref=(0.005, 1))
    _add_actuators(root)
    return root


def scene_xml(
    add_objects: Callable[[ET.Element], None] | None = None,
    offscreen: tuple[int, int] = (480, 640),
    exclusions: Sequence[tuple[str, str]] = (),
) -> str:
    """The complete MJCF text of a task scene (see :func:`scene`)."""
    root = scene(add_objects, offscreen, exclusions)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")
