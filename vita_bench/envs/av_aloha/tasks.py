"""The five AV-ALOHA tasks as data: objects, start layout, contact facts and stage rule.

A :class:`TaskDef` says everything that differs between tasks; :class:`~vita_bench.envs.av_aloha.env.AVAlohaEnv`
does the rest.  Facts are read from the simulation after every step (:class:`Touch`: any contact
between two geom groups; :class:`BoxOverlap` and :class:`SphereInBox`: geometric overlaps of the
collision-free "pin" geoms) and passed by name to the task's rule in
:mod:`~vita_bench.envs.av_aloha.rules`, together with the task's sticky flags.

Geom groups are written as a geom name, or a prefix ending in ``*`` (``"wall-*"``; ``"left*"`` is
every geom of the left arm).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vita_bench.envs.av_aloha import model as mdl
from vita_bench.envs.av_aloha import rules
from vita_bench.envs.av_aloha.model import add

Range = tuple[float, float]


@dataclass(frozen=True)
class Placement:
    """Start position of free bodies: each coordinate fixed or drawn uniformly, in x, y, z order."""

    joints: tuple[str, ...]
    x: float | Range
    y: float | Range
    z: float | Range = 0.0

    def draw(self, rng: np.random.Generator) -> tuple[float, float, float]:
        return tuple(rng.uniform(*v) if isinstance(v, tuple) else v for v in (self.x, self.y, self.z))


@dataclass(frozen=True)
class Touch:
    """Whether any geom of group ``a`` is in contact with any geom of group ``b``."""

    a: str
    b: str


@dataclass(frozen=True)
class BoxOverlap:
    """Whether geoms ``a`` and ``b`` interpenetrate as oriented boxes (a cylinder as its bounding box)."""

    a: str
    b: str


@dataclass(frozen=True)
class SphereInBox:
    """Whether the sphere geom ``sphere`` interpenetrates the box geom ``box``."""

    sphere: str
    box: str


Fact = Touch | BoxOverlap | SphereInBox


@dataclass(frozen=True)
class TaskDef:
    """One AV-ALOHA task.

    ``rule`` gets every fact and every sticky flag as keyword arguments; it returns the stage, or
    ``(stage, *flags)`` in ``sticky`` order when the task has sticky flags (cleared at reset).
    """

    name: str
    max_stage: int
    add_objects: Callable[[ET.Element], None]
    """Adds the task's bodies to the ``<worldbody>``."""
    object_joints: tuple[str, ...]
    placements: tuple[Placement, ...]
    facts: dict[str, Fact]
    rule: Callable[..., int | tuple]
    sticky: tuple[str, ...] = ()
    contact_exclusions: tuple[tuple[str, str], ...] = ()
    """Body pairs whose contacts are switched off."""


_PIN = dict(contype=0, conaffinity=0, group=3, mass=0, rgba=(0, 0, 0, 0))  # a collision-free sensor geom
_NT = mdl.NO_TABLE_BIT


def _free_body(world: ET.Element, name: str, pos, joint: dict | None = None) -> ET.Element:
    """A body with a free joint ``{name}_joint`` (``joint``: its extra attributes)."""
    body = add(world, "body", name=name, pos=pos)
    if joint is None:
        add(body, "freejoint", name=f"{name}_joint")
    else:
        add(body, "joint", name=f"{name}_joint", type="free", **joint)
    return body


def _box(body: ET.Element, name: str | None, size, pos, **attrs) -> None:
    add(body, "geom", name=name, type="box", size=size, pos=pos, **attrs)


def _arm_touches(obj: str, **more: Fact) -> dict[str, Fact]:
    return {"touch_right": Touch(obj, "right*"), "touch_left": Touch(obj, "left*"), "on_table": Touch(obj, "table"),
            **more}


def _cube_objects(world: ET.Element) -> None:
    cube = _free_body(world, "cube", (0, 0.1, 0))
    _box(cube, "cube", (0.015, 0.015, 0.015), (0, 0, 0.02), rgba=(0.85, 0.1, 0.1, 1), solref=(0.01, 1), mass=0.027,
         contype=1, conaffinity=1)


CUBE_TRANSFER = TaskDef(
    name="CubeTransfer",
    max_stage=4,
    add_objects=_cube_objects,
    object_joints=("cube_joint",),
    placements=(Placement(("cube_joint",), x=(-0.05, 0.05), y=(0.05, 0.15)),),
    facts=_arm_touches("cube"),
    rule=rules.cube_transfer_stage,
    sticky=("grasped_right",),
)


def _needle_objects(world: ET.Element) -> None:
    needle = _free_body(world, "needle", (0.17, 0.05, 0))
    _box(needle, "needle", (0.05, 0.01, 0.01), (0, 0, 0.01), rgba=(0.3, 0.8, 0.3, 1), friction=(1, 0.005, 0.0001),
         solref=(0.01, 1), mass=0.04, contype=1, conaffinity=1 | _NT)
    _box(needle, "pin-needle", (0.003, 0.01, 0.01), (0, 0, 0.01), **_PIN)
    wall = _free_body(world, "wall", (0, 0.05, 0))
    look = dict(rgba=(0.8, 0.4, 0.4, 1), friction=(0.01, 0.005, 0.0001))
    _box(wall, "wall-1", (0.05, 0.1, 0.01), (0, 0, 0.01), mass=100, contype=1, conaffinity=1, **look)
    # The upright parts stand on the 100 kg base plate; their (redundant) contacts with the
    # table are switched off, they still collide with the needle and the robot.
    upright = dict(mass=1, contype=_NT, conaffinity=_NT, **look)
    _box(wall, "wall-2", (0.01, 0.0425, 0.0425), (0, 0.0575, 0.0425), **upright)
    _box(wall, "wall-3", (0.01, 0.0425, 0.0425), (0, -0.0575, 0.0425), **upright)
    _box(wall, "wall-4", (0.01, 0.015, 0.0175), (0, 0, 0.0175), **upright)
    _box(wall, "wall-5", (0.01, 0.015, 0.01), (0, 0, 0.075), **upright)
    _box(wall, "pin-wall", (0.01, 0.01, 0.01), (0, 0, 0.05), **_PIN)


THREAD_NEEDLE = TaskDef(
    name="ThreadNeedle",
    max_stage=5,
    add_objects=_needle_objects,
    object_joints=("needle_joint", "wall_joint"),
    placements=(
        Placement(("needle_joint",), x=(0.15, 0.2), y=(-0.025, 0.1)),
        Placement(("wall_joint",), x=(-0.025, 0.025), y=(-0.025, 0.1)),
    ),
    facts=_arm_touches(
        "needle",
        touch_wall=Touch("needle", "wall-*"),
        pin_overlap=BoxOverlap("pin-needle", "pin-wall"),  # the needle centred in the hole
        in_wall=BoxOverlap("needle", "pin-wall"),  # not yet pulled out
    ),
    rule=rules.thread_needle_stage,
    sticky=("threaded",),
)


def _slot_objects(world: ET.Element) -> None:
    stick = _free_body(world, "stick", (0, -0.05, 0))
    _box(stick, "stick", (0.17, 0.013, 0.02), (0, 0, 0.02), rgba=(0.4, 0.8, 0.4, 1), mass=0.354, contype=1,
         conaffinity=1 | _NT)
    _box(stick, "pin-stick", (0.02, 0.013, 0.005), (0, 0, 0.01), **_PIN)
    # The slot (2 x 50 kg, effectively immovable) is held by a huge free-joint damping (the
    # original's trick for the hook; Euler integrates it implicitly) instead of resting on the
    # table: its walls skip the table contacts, which are the costliest of this scene.
    slot = _free_body(world, "slot", (0, 0.12, 0), joint=dict(damping=1e9))
    side = dict(rgba=(0.8, 0.4, 0.4, 1), friction=(0.05, 0.005, 0.0001), mass=50, contype=_NT, conaffinity=_NT)
    _box(slot, "slot-1", (0.1, 0.015, 0.02), (0, 0.032, 0.02), **side)
    _box(slot, "slot-2", (0.1, 0.015, 0.02), (0, -0.032, 0.02), **side)
    _box(slot, "pin-slot", (0.07, 0.015, 0.005), (0, 0, 0.01), **_PIN)


SLOT_INSERTION = TaskDef(
    name="SlotInsertion",
    max_stage=4,
    add_objects=_slot_objects,
    object_joints=("stick_joint", "slot_joint"),
    placements=(
        Placement(("slot_joint",), x=(-0.05, 0.05), y=(0.10, 0.15)),
        Placement(("stick_joint",), x=(-0.08, 0.08), y=(-0.10, 0.0)),
    ),
    facts=_arm_touches("stick", touch_target=Touch("stick", "slot-*"), pin_overlap=BoxOverlap("pin-stick", "pin-slot")),
    rule=rules.slot_insertion_stage,
)


def _hook_objects(world: ET.Element) -> None:
    wall = add(world, "body", name="wall", pos=(0, 0, 0))
    _box(wall, "wall", (0.4, 0.01, 0.3), (0, 0.31, 0.3), rgba=(0.6, 0.6, 0.62, 1), friction=(0.5, 0.005, 0.0001),
         contype=1, conaffinity=1)
    slippery = dict(friction=(0.01, 0.005, 0.0001), solref=(0.01, 1), contype=1, conaffinity=1)
    hook = _free_body(world, "hook", (0, 0.3, 0.25), joint=dict(damping=1e9, armature=0.001))
    add(hook, "geom", name="hook", type="cylinder", size=(0.006, 0.1), euler=(1.3, 0, 0), rgba=(0.2, 0.3, 0.9, 1),
        mass=0.0226, **slippery)
    add(hook, "geom", name="pin-hook", type="cylinder", size=(0.005, 0.075), euler=(1.3, 0, 0),
        **dict(_PIN, mass=0.0118))
    package = _free_body(world, "package", (0, 0.07, 0))
    red = (0.85, 0.15, 0.1, 1)
    _box(package, "package-1", (0.05, 0.015, 0.05), (0, -0.01, 0.05), rgba=red, friction=(0.5, 0.005, 0.0001),
         density=500, contype=1, conaffinity=1)
    _box(package, "package-2", (0.005, 0.005, 0.015), (-0.015, 0, 0.115), rgba=red, **slippery)  # the handle
    _box(package, "package-3", (0.005, 0.005, 0.015), (0.015, 0, 0.115), rgba=red, **slippery)
    _box(package, "package-4", (0.02, 0.005, 0.005), (0, 0, 0.125), rgba=red, **slippery)
    _box(package, "pin-package", (0.01, 0.003, 0.01), (0, 0, 0.11), **_PIN)


HOOK_PACKAGE = TaskDef(
    name="HookPackage",
    max_stage=4,
    add_objects=_hook_objects,
    object_joints=("package_joint", "hook_joint"),
    placements=(
        Placement(("hook_joint",), x=(-0.1, 0.1), y=0.3, z=(0.2, 0.3)),
        Placement(("package_joint",), x=(-0.1, 0.1), y=(0.0, 0.15)),
    ),
    facts=_arm_touches(
        "package-*", touch_target=Touch("package-*", "hook"), pin_overlap=BoxOverlap("pin-package", "pin-hook")
    ),
    rule=rules.hook_package_stage,
    contact_exclusions=(("hook", "wall"),),
)


def _tube(world: ET.Element, name: str, pos) -> ET.Element:
    """An open test tube (10 cm tall): four walls that skip the table and a base plate."""
    tube = _free_body(world, name, pos, joint=dict(armature=1e-5))
    glass = dict(rgba=(1, 1, 1, 0.5), friction=(0.6, 0.005, 0.0001), mass=0.02)
    wall = dict(contype=_NT, conaffinity=_NT, **glass)
    _box(tube, f"{name}-1", (0.015, 0.0035, 0.05), (0, 0.015, 0.05), **wall)
    _box(tube, f"{name}-2", (0.015, 0.0035, 0.05), (0, -0.015, 0.05), **wall)
    _box(tube, f"{name}-3", (0.015, 0.0035, 0.05), (0.015, 0, 0.05), euler=(0, 0, 1.57), **wall)
    _box(tube, f"{name}-4", (0.015, 0.0035, 0.05), (-0.015, 0, 0.05), euler=(0, 0, 1.57), **wall)
    _box(tube, f"{name}-5", (0.02, 0.02, 0.005), (0, 0, 0.005), contype=1, conaffinity=1 | _NT, **glass)
    return tube


def _pour_objects(world: ET.Element) -> None:
    ball = _free_body(world, "ball", (0.07, 0, 0), joint=dict(armature=1.75e-6))
    add(ball, "geom", name="ball", type="sphere", size=0.005, pos=(0, 0, 0.04), rgba=(0.9, 0.1, 0.1, 1),
        friction=(1e-5, 0.005, 0.0001), mass=0.00052, contype=1, conaffinity=1 | _NT)
    _tube(world, "tube1", (0.07, 0, 0))
    tube2 = _tube(world, "tube2", (-0.07, 0, 0))
    _box(tube2, "pin", (0.012, 0.012, 0.04), (0, 0, 0.045), **_PIN)  # the inside of tube 2


POUR_TEST_TUBE = TaskDef(
    name="PourTestTube",
    max_stage=3,
    add_objects=_pour_objects,
    object_joints=("ball_joint", "tube1_joint", "tube2_joint"),
    placements=(
        Placement(("ball_joint", "tube1_joint"), x=(0.05, 0.1), y=(-0.05, 0.05)),  # the ball starts in tube 1
        Placement(("tube2_joint",), x=(-0.1, -0.05), y=(-0.05, 0.05)),
    ),
    facts={
        "right_tube1": Touch("tube1-*", "right*"),
        "left_tube2": Touch("tube2-*", "left*"),
        "tube1_on_table": Touch("tube1-*", "table"),
        "tube2_on_table": Touch("tube2-*", "table"),
        "ball_in_tube2": SphereInBox("ball", "pin"),
    },
    rule=rules.pour_test_tube_stage,
)

TASKS: dict[str, TaskDef] = {
    t.name: t for t in (CUBE_TRANSFER, THREAD_NEEDLE, SLOT_INSERTION, HOOK_PACKAGE, POUR_TEST_TUBE)
}
