"""Robomimic tasks (robosuite, Panda, OSC_POSE at 20 Hz): Square and Can.

The tasks are registered by :mod:`vita_bench.envs.registry`; robosuite itself is imported only when one of the
environments is built (see :mod:`vita_bench.envs.robomimic._robosuite`).
"""

from vita_bench.envs.spec import PRIVILEGED_TRUNK, CpuRecipe, TaskSpec

_COMMON = dict(
    family="robomimic",
    action_dim=7,
    state_dim=43,
    env_state_dim=14,
    fps=20.0,
    camera="agentview",
    image_size=(84, 84),
    default_train_steps=2000,
    # measured on Square (docs/results/2026-12-17-image-pretrained.md): the privileged trunk, 46.5% in
    # 72 minutes end to end on a 2-core EPYC; OSC deltas are not proprio targets, so chunks stay absolute
    cpu_image_recipe=CpuRecipe(steps=12000, batch_size=128, settings=PRIVILEGED_TRUNK),
)

CAN = TaskSpec(
    name="Can",
    env_entry_point="vita_bench.envs.robomimic.env:CanEnv",
    expert_entry_point="vita_bench.envs.robomimic.expert:CanExpert",
    max_episode_steps=200,
    paper_demos=192,
    scene_cameras=("frontview", "birdview", "agentview", "robot0_robotview", "robot0_eye_in_hand"),
    **_COMMON,
)

SQUARE = TaskSpec(
    name="Square",
    env_entry_point="vita_bench.envs.robomimic.env:SquareEnv",
    expert_entry_point="vita_bench.envs.robomimic.expert:SquareExpert",
    max_episode_steps=400,
    paper_demos=175,
    scene_cameras=("frontview", "birdview", "agentview", "sideview", "robot0_robotview", "robot0_eye_in_hand"),
    **_COMMON,
)
