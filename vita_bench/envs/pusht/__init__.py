"""PushT: push a T-shaped block onto a T-shaped goal region (pymunk 7)."""

from vita_bench.envs.spec import PRIVILEGED_TRUNK, CpuRecipe, TaskSpec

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
        # Issue #25's best image PushT run (docs/results/2026-12-17-relative-chunks.md): the privileged
        # trunk on 1000 demos with relative chunks, 42% in 50 minutes end to end on a 2-core EPYC.
        cpu_image_recipe=CpuRecipe(steps=24000, batch_size=128, demos=1000,
                                   settings=(*PRIVILEGED_TRUNK, ("action_frame", "relative"))),
        # The main job's recipe (docs/results/2026-12-17-pusht-state-recipe.md): 1000 scripted demos
        # gave 21% against 200's 14% at 6000 steps, batch 128 beat batch 64 at equal CPU time, 8000
        # steps of the state VITA train in about 11 CPU minutes on the project's slower CPUs, and
        # chunks relative to the agent reached a higher coverage than absolute ones on two seeds.
        cpu_state_recipe=CpuRecipe(steps=8000, batch_size=128, demos=1000, settings=(("action_frame", "relative"),)),
        action_reference=(0, 1),  # the action is the agent's target position
        extra_metrics=("coverage",),
        store_info_keys=("state",),
    )
)
