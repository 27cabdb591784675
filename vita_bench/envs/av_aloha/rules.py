"""Stage rules of the AV-ALOHA tasks, as pure functions of contact facts.

Each rule takes booleans read from the simulation (who touches the object, whether it lies on the
table, pin overlaps) plus the task's sticky flags and returns ``(stage, flags)``.  Stages are
evaluated in order and a later true condition overwrites an earlier one, so the stage can go down
again (e.g. a dropped cube); success is the final stage reached at any step.
"""

from __future__ import annotations

import numpy as np


def cube_transfer_stage(
    touch_right: bool, touch_left: bool, on_table: bool, grasped_right: bool
) -> tuple[int, bool]:
    """CubeTransfer (max 4). Returns ``(stage, grasped_right)``."""
    stage = 0
    if touch_right:
        stage = 1
    if touch_right and not on_table and not touch_left:
        stage = 2
        grasped_right = True
    if touch_right and touch_left and not on_table and grasped_right:
        stage = 3
    if touch_left and not touch_right and not on_table and grasped_right:
        stage = 4
    return stage, grasped_right


def thread_needle_stage(
    touch_right: bool,
    touch_left: bool,
    on_table: bool,
    touch_wall: bool,
    pin_overlap: bool,
    in_wall: bool,
    threaded: bool,
) -> tuple[int, bool]:
    """ThreadNeedle (max 5). Returns ``(stage, threaded)``.

    ``pin_overlap``: the needle's centre pin overlaps the pin inside the hole (needle centred in
    the wall); ``in_wall``: the needle body still overlaps that pin (needle not yet pulled out).
    """
    stage = 0
    if touch_right:
        stage = 1
    if touch_right and not on_table:
        stage = 2
    if touch_wall and not on_table:
        stage = 3
    if pin_overlap:
        threaded = True
    if threaded:
        stage = 4
    if touch_left and not touch_right and not on_table and not in_wall and threaded:
        stage = 5
    return stage, threaded


# ----------------------------------------------------------------------------------------------
def boxes_overlap(p1, R1, h1, p2, R2, h2, eps: float = 0.0) -> bool:
    """Whether two oriented boxes (centre, rotation matrix, half sizes) interpenetrate.

    Separating-axis test over the 15 candidate axes; touching faces do not count.
    """
    p1, p2 = np.asarray(p1, float), np.asarray(p2, float)
    A, B = np.asarray(R1, float).reshape(3, 3), np.asarray(R2, float).reshape(3, 3)
    h1, h2 = np.asarray(h1, float), np.asarray(h2, float)
    t = p2 - p1
    cross = np.cross(A.T[:, None, :], B.T[None, :, :]).reshape(9, 3)
    n = np.linalg.norm(cross, axis=1)
    axes = np.concatenate([A.T, B.T, cross[n > 1e-9] / n[n > 1e-9, None]])
    r1 = np.abs(axes @ A) @ h1
    r2 = np.abs(axes @ B) @ h2
    return bool(np.all(np.abs(axes @ t) < r1 + r2 - eps))


def lift_and_place_stage(
    touch_right: bool, touch_left: bool, on_table: bool, touch_target: bool, pin_overlap: bool
) -> int:
    """Two-handed lift-and-place (max 4): both grippers hold the object (1), lift it (2), it
    touches the target off the table (3), its pin overlaps the target's pin (4)."""
    stage = 0
    if touch_right and touch_left:
        stage = 1
    if touch_right and touch_left and not on_table:
        stage = 2
    if touch_target and not on_table:
        stage = 3
    if pin_overlap:
        stage = 4
    return stage


slot_insertion_stage = lift_and_place_stage
"""SlotInsertion: the target is the pink slot; the stick's pin inside the channel ends it."""
hook_package_stage = lift_and_place_stage
"""HookPackage: the target is the blue hook; the handle hole on the hook ends it."""


def pour_test_tube_stage(
    right_tube1: bool, left_tube2: bool, tube1_on_table: bool, tube2_on_table: bool, ball_in_tube2: bool
) -> int:
    """PourTestTube (max 3): right holds tube 1 (with the ball), left tube 2; pour the ball."""
    stage = 0
    if right_tube1 and left_tube2:
        stage = 1
    if right_tube1 and left_tube2 and not tube1_on_table and not tube2_on_table:
        stage = 2
    if ball_in_tube2:
        stage = 3
    return stage


def sphere_box_overlap(c, r, p, R, h) -> bool:
    """Whether a sphere (centre, radius) interpenetrates an oriented box."""
    local = np.asarray(R, float).reshape(3, 3).T @ (np.asarray(c, float) - np.asarray(p, float))
    d = local - np.clip(local, -np.asarray(h), np.asarray(h))
    return bool(d @ d < r * r)
