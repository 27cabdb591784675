"""PushT: push a T-shaped block onto a T-shaped goal region (pymunk 7)."""

from vita_bench.envs.spec import TaskSpec

PUSHT = (  # registered by vita_bench.envs.registry, which lists every task
    TaskSpec(
        name="PushT",
        family="pusht",
        env_entry_point="vita_bench.envs.pusht.env:PushTEnv",
        expert_entry_point="vita_bench.envs.pusht.expert:PushTExpert",
        action_dim=2,
        state_dim=2,
        env_state_dim=16,
        fps=10.0,
        max_episode_steps=300,
        camera="top",
        image_size=(96, 96),
        paper_demos=200,
        default_train_steps=10000,
        cpu_image_steps=6000,
        extra_metrics=("coverage",),
        store_info_keys=("state",),
    )
)
