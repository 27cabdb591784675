"""AV-ALOHA: bimanual manipulation with an active-vision camera arm (MuJoCo, own primitive model).

Two ViperX-300s-style arms and a 7-DoF camera arm carrying the stereo pair ``zed_cam_left`` /
``zed_cam_right``; 21-D joint state and absolute joint-target actions (see
:mod:`vita_bench.envs.av_aloha.env`).  Tasks: CubeTransfer, ThreadNeedle (200 paper demos each),
SlotInsertion, HookPackage, PourTestTube (100 each), defined as data in
:mod:`vita_bench.envs.av_aloha.tasks`; scripted experts in
:mod:`vita_bench.envs.av_aloha.expert`, stage rules in :mod:`vita_bench.envs.av_aloha.rules`.

Kinematics, joint ranges, gains, damping, armature, friction loss, masses, gripper mapping,
camera poses, physics options, object sizes/masses/frictions, placement ranges and stage rules
follow the original simulator.  Deliberate differences (speed, clean-room geometry):

* geometry is capsules and boxes; each finger has one named pad geom (``{side}_left_finger``,
  ``{side}_right_finger``, the last 2.6 cm, 1.2 cm tall, 5 mm below the mid-plane); the tiny
  ``*_g0..g2`` fingertip spheres are left out.  The two fingers of a gripper do not collide with
  each other; a lower finger limit at their touching point (q = 0.00785) replaces that contact,
  so a gripper closed on nothing still reads ~0.17.
* front frame: posts, top bar, camera mount and braces only (no floor rails); no shadows, no
  multisampling, no light randomisation.
* "pin" sensor geoms have no collision; their overlaps are computed geometrically (oriented-box
  separating-axis test; the hook pin is taken as its bounding box).
* contacts that only cost time are switched off: the upright parts of the needle wall and of the
  test tubes do not touch the table (their base plates do), the slot is held in place by a 1e9
  free-joint damping (the original's trick for the hook) instead of resting on the table, and the
  hook does not collide with the wall it sticks in.
* object layouts come from the environment's own seeded ``np_random``.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the user chose otherwise

from vita_bench.envs.spec import CpuRecipe, TaskSpec  # noqa: E402

_COMMON = dict(
    family="av_aloha",
    action_dim=21,
    state_dim=21,
    action_reference=tuple(range(21)),  # joint (and gripper) targets, in agent_pos's order
    fps=25.0 / 3.0,
    max_episode_steps=125,
    camera="zed_cam_left",
    scene_cameras=("overhead_cam", "worms_eye_cam", "teleoperator_pov", "collaborator_pov", "wrist_cam_left",
                   "wrist_cam_right", "zed_cam_left", "zed_cam_right"),
    image_size=(240, 320),
    crop_shape=(224, 308),  # the VITA configs: resize to 240x320, random-crop 224x308
    default_train_steps=2000,
    cpu_image_size=(72, 96),
    # measured on ThreadNeedle (docs/results/2026-12-17-image-pretrained.md): the privileged trunk with
    # 3000 pretraining steps and relative chunks, 57% in 44 minutes end to end on a 2-core EPYC
    cpu_image_recipe=CpuRecipe(steps=16000, batch_size=128, settings=(
        ("trunk_pretrain_steps", "3000"), ("frozen_backbone", "true"), ("action_frame", "relative"))),
    extra_metrics=("stage",),
    # 1: an object fallen off the table ends the episode; physics that MuJoCo reset truncates it
    env_revision=1,
)

# name, environment-state size (7 per free object), the paper's demo count
TASKS = tuple(
    TaskSpec(
        name=name,
        env_entry_point=f"vita_bench.envs.av_aloha.env:{name}Env",
        expert_entry_point=f"vita_bench.envs.av_aloha.expert:{name}Expert",
        env_state_dim=env_state_dim,
        paper_demos=paper_demos,
        **_COMMON,
    )
    for name, env_state_dim, paper_demos in (
        ("CubeTransfer", 7, 200),
        ("ThreadNeedle", 14, 200),
        ("SlotInsertion", 14, 100),
        ("HookPackage", 14, 100),
        ("PourTestTube", 21, 100),
    )
)
"""The five tasks, in the order of the task table (registered by :mod:`vita_bench.envs.registry`)."""
