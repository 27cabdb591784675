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

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vita_bench.envs.av_aloha import model as mdl
from vita_bench.envs.av_aloha import rules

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
    objects_xml: str
    object_joints: tuple[str, ...]
    placements: tuple[Placement, ...]
    facts: dict[str, Fact]
    rule: Callable[..., int | tuple]
    sticky: tuple[str, ...] = ()
    contact_xml: str = ""
    """Extra ``<contact>`` entries (exclusions) of the scene."""
    description: str = field(default="", compare=False)


_PIN = 'contype="0" conaffinity="0" group="3" mass="0" rgba="0 0 0 0"'
_NT = mdl.NO_TABLE_BIT


def _arm_touches(obj: str, **more: Fact) -> dict[str, Fact]:
    return {"touch_right": Touch(obj, "right*"), "touch_left": Touch(obj, "left*"), "on_table": Touch(obj, "table"),
            **more}


CUBE_TRANSFER = TaskDef(
    name="CubeTransfer",
    description="The right arm picks up the red cube and hands it over to the left arm.",
    max_stage=4,
    objects_xml="""
    <body name="cube" pos="0 0.1 0">
      <freejoint name="cube_joint"/>
      <geom name="cube" type="box" size="0.015 0.015 0.015" pos="0 0 0.02" rgba="0.85 0.1 0.1 1"
        solref="0.01 1" mass="0.027" contype="1" conaffinity="1"/>
    </body>""",
    object_joints=("cube_joint",),
    placements=(Placement(("cube_joint",), x=(-0.05, 0.05), y=(0.05, 0.15)),),
    facts=_arm_touches("cube"),
    rule=rules.cube_transfer_stage,
    sticky=("grasped_right",),
)

_WALL = 'rgba="0.8 0.4 0.4 1" friction="0.01 0.005 0.0001"'
# The upright parts stand on the 100 kg base plate; their (redundant) contacts with the table are
# switched off, they still collide with the needle and the robot.
_WALL_UP = f'{_WALL} contype="{_NT}" conaffinity="{_NT}"'

THREAD_NEEDLE = TaskDef(
    name="ThreadNeedle",
    description="The right arm threads the needle through the hole in the wall; the left pulls it out.",
    max_stage=5,
    objects_xml=f"""
    <body name="needle" pos="0.17 0.05 0">
      <freejoint name="needle_joint"/>
      <geom name="needle" type="box" size="0.05 0.01 0.01" pos="0 0 0.01" rgba="0.3 0.8 0.3 1"
        friction="1 0.005 0.0001" solref="0.01 1" mass="0.04" contype="1" conaffinity="{1 | _NT}"/>
      <geom name="pin-needle" type="box" size="0.003 0.01 0.01" pos="0 0 0.01" {_PIN}/>
    </body>
    <body name="wall" pos="0 0.05 0">
      <freejoint name="wall_joint"/>
      <geom name="wall-1" type="box" size="0.05 0.1 0.01" pos="0 0 0.01" mass="100" {_WALL} contype="1" conaffinity="1"/>
      <geom name="wall-2" type="box" size="0.01 0.0425 0.0425" pos="0 0.0575 0.0425" mass="1" {_WALL_UP}/>
      <geom name="wall-3" type="box" size="0.01 0.0425 0.0425" pos="0 -0.0575 0.0425" mass="1" {_WALL_UP}/>
      <geom name="wall-4" type="box" size="0.01 0.015 0.0175" pos="0 0 0.0175" mass="1" {_WALL_UP}/>
      <geom name="wall-5" type="box" size="0.01 0.015 0.01" pos="0 0 0.075" mass="1" {_WALL_UP}/>
      <geom name="pin-wall" type="box" size="0.01 0.01 0.01" pos="0 0 0.05" {_PIN}/>
    </body>""",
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

# The slot (2 x 50 kg, effectively immovable) is held by a huge free-joint damping (the original's
# trick for the hook; Euler integrates it implicitly) instead of resting on the table: its walls
# skip the table contacts, which are the costliest of this scene.
_SLOT = f'rgba="0.8 0.4 0.4 1" friction="0.05 0.005 0.0001" mass="50" contype="{_NT}" conaffinity="{_NT}"'

SLOT_INSERTION = TaskDef(
    name="SlotInsertion",
    description="Both arms pick up the stick and insert it into the slot.",
    max_stage=4,
    objects_xml=f"""
    <body name="stick" pos="0 -0.05 0">
      <freejoint name="stick_joint"/>
      <geom name="stick" type="box" size="0.17 0.013 0.02" pos="0 0 0.02" rgba="0.4 0.8 0.4 1"
        mass="0.354" contype="1" conaffinity="{1 | _NT}"/>
      <geom name="pin-stick" type="box" size="0.02 0.013 0.005" pos="0 0 0.01" {_PIN}/>
    </body>
    <body name="slot" pos="0 0.12 0">
      <joint name="slot_joint" type="free" damping="1e9"/>
      <geom name="slot-1" type="box" size="0.1 0.015 0.02" pos="0 0.032 0.02" {_SLOT}/>
      <geom name="slot-2" type="box" size="0.1 0.015 0.02" pos="0 -0.032 0.02" {_SLOT}/>
      <geom name="pin-slot" type="box" size="0.07 0.015 0.005" pos="0 0 0.01" {_PIN}/>
    </body>""",
    object_joints=("stick_joint", "slot_joint"),
    placements=(
        Placement(("slot_joint",), x=(-0.05, 0.05), y=(0.10, 0.15)),
        Placement(("stick_joint",), x=(-0.08, 0.08), y=(-0.10, 0.0)),
    ),
    facts=_arm_touches("stick", touch_target=Touch("stick", "slot-*"), pin_overlap=BoxOverlap("pin-stick", "pin-slot")),
    rule=rules.slot_insertion_stage,
)

_HOOK = 'friction="0.01 0.005 0.0001" solref="0.01 1" contype="1" conaffinity="1"'
_PACKAGE = 'rgba="0.85 0.15 0.1 1"'

HOOK_PACKAGE = TaskDef(
    name="HookPackage",
    description="Both arms lift the package and hang its handle on the hook in the wall.",
    max_stage=4,
    objects_xml=f"""
    <body name="wall" pos="0 0 0">
      <geom name="wall" type="box" size="0.4 0.01 0.3" pos="0 0.31 0.3" rgba="0.6 0.6 0.62 1"
        friction="0.5 0.005 0.0001" contype="1" conaffinity="1"/>
    </body>
    <body name="hook" pos="0 0.3 0.25">
      <joint name="hook_joint" type="free" damping="1e9" armature="0.001"/>
      <geom name="hook" type="cylinder" size="0.006 0.1" euler="1.3 0 0" rgba="0.2 0.3 0.9 1" mass="0.0226" {_HOOK}/>
      <geom name="pin-hook" type="cylinder" size="0.005 0.075" euler="1.3 0 0" mass="0.0118"
        contype="0" conaffinity="0" group="3" rgba="0 0 0 0"/>
    </body>
    <body name="package" pos="0 0.07 0">
      <freejoint name="package_joint"/>
      <geom name="package-1" type="box" size="0.05 0.015 0.05" pos="0 -0.01 0.05" {_PACKAGE}
        friction="0.5 0.005 0.0001" density="500" contype="1" conaffinity="1"/>
      <geom name="package-2" type="box" size="0.005 0.005 0.015" pos="-0.015 0 0.115" {_PACKAGE} {_HOOK}/>
      <geom name="package-3" type="box" size="0.005 0.005 0.015" pos="0.015 0 0.115" {_PACKAGE} {_HOOK}/>
      <geom name="package-4" type="box" size="0.02 0.005 0.005" pos="0 0 0.125" {_PACKAGE} {_HOOK}/>
      <geom name="pin-package" type="box" size="0.01 0.003 0.01" pos="0 0 0.11" {_PIN}/>
    </body>""",
    object_joints=("package_joint", "hook_joint"),
    placements=(
        Placement(("hook_joint",), x=(-0.1, 0.1), y=0.3, z=(0.2, 0.3)),
        Placement(("package_joint",), x=(-0.1, 0.1), y=(0.0, 0.15)),
    ),
    facts=_arm_touches(
        "package-*", touch_target=Touch("package-*", "hook"), pin_overlap=BoxOverlap("pin-package", "pin-hook")
    ),
    rule=rules.hook_package_stage,
    contact_xml='<exclude body1="hook" body2="wall"/>',
)


def _tube_xml(name: str, pos: str) -> str:
    g = 'rgba="1 1 1 0.5" friction="0.6 0.005 0.0001" mass="0.02"'
    wall = f'{g} contype="{_NT}" conaffinity="{_NT}"'
    return f"""
    <body name="{name}" pos="{pos}">
      <joint name="{name}_joint" type="free" armature="1e-5"/>
      <geom name="{name}-1" type="box" size="0.015 0.0035 0.05" pos="0 0.015 0.05" {wall}/>
      <geom name="{name}-2" type="box" size="0.015 0.0035 0.05" pos="0 -0.015 0.05" {wall}/>
      <geom name="{name}-3" type="box" size="0.015 0.0035 0.05" pos="0.015 0 0.05" euler="0 0 1.57" {wall}/>
      <geom name="{name}-4" type="box" size="0.015 0.0035 0.05" pos="-0.015 0 0.05" euler="0 0 1.57" {wall}/>
      <geom name="{name}-5" type="box" size="0.02 0.02 0.005" pos="0 0 0.005" {g} contype="1" conaffinity="{1 | _NT}"/>"""


POUR_TEST_TUBE = TaskDef(
    name="PourTestTube",
    description="The right arm lifts tube 1 holding a ball, the left tube 2; pour the ball into tube 2.",
    max_stage=3,
    objects_xml=f"""
    <body name="ball" pos="0.07 0 0">
      <joint name="ball_joint" type="free" armature="1.75e-6"/>
      <geom name="ball" type="sphere" size="0.005" pos="0 0 0.04" rgba="0.9 0.1 0.1 1"
        friction="1e-5 0.005 0.0001" mass="0.00052" contype="1" conaffinity="{1 | _NT}"/>
    </body>{_tube_xml("tube1", "0.07 0 0")}
    </body>{_tube_xml("tube2", "-0.07 0 0")}
      <geom name="pin" type="box" size="0.012 0.012 0.04" pos="0 0 0.045" {_PIN}/>
    </body>""",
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

TASKS: dict[str, TaskDef] = {t.name: t for t in (CUBE_TRANSFER, THREAD_NEEDLE, SLOT_INSERTION, HOOK_PACKAGE, POUR_TEST_TUBE)}
