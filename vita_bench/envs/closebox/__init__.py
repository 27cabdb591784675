"""CloseBox: close a box's hinged lid by pushing its flap (RLBench-style; MuJoCo, Franka Panda).

Registered by :mod:`vita_bench.envs.registry`; MuJoCo and the scene are built only when the environment is made.
"""

from vita_bench.envs.spec import CPU_IMAGE_BATCH_SIZE, PRIVILEGED_TRUNK, CpuRecipe, TaskSpec

CLOSEBOX = TaskSpec(
    name="CloseBox",
    family="closebox",
    env_entry_point="vita_bench.envs.closebox.env:CloseBoxEnv",
    expert_entry_point="vita_bench.envs.closebox.expert:CloseBoxExpert",
    action_dim=9,
    state_dim=9,
    action_reference=tuple(range(9)),  # position-actuator targets of the 7 joints and 2 fingers
    env_state_dim=8,
    fps=20.0,
    max_episode_steps=200,
    camera="head_cam",
    scene_cameras=("head_cam", "front"),
    image_size=(128, 128),
    paper_demos=200,
    default_train_steps=2000,
    cpu_image_size=(64, 64),
    # the privileged trunk: 100% on 200 episodes in 13.5 minutes end to end on a 2-core EPYC
    # (docs/results/2026-12-17-image-pretrained.md)
    cpu_image_recipe=CpuRecipe(steps=4000, batch_size=CPU_IMAGE_BATCH_SIZE, settings=PRIVILEGED_TRUNK),
    env_revision=1,  # 1: physics that MuJoCo reset truncates the episode
)
