"""Task specifications: what every vita-bench task declares about itself."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class CpuRecipe:
    """A task's CPU recipe for one observation mode, chosen from measured runs: what ``--preset cpu``
    trains when no ``--steps``, ``--batch-size`` or ``--demo-episodes`` is given, and the policy config
    fields it sets (a ``--set`` of the same field wins). The settings join the run's overrides, so a
    run under them is named by them: a recipe that changes makes new run ids, never a stale match."""

    steps: int
    batch_size: int
    demos: int | None = None
    """Scripted demos to train on; ``None``: the paper's count for the task."""
    settings: tuple[tuple[str, str], ...] = ()
    """``(field, value)`` pairs set as ``--set field=value`` would, on policies whose config has the field."""

    def describe(self, paper_demos: int) -> str:
        """``steps x batch, N demos[, field=value ...]``, as ``vita-bench tasks`` prints it."""
        text = f"{self.steps} x {self.batch_size}, {self.demos or paper_demos} demos"
        return text + (", " + " ".join(f"{k}={v}" for k, v in self.settings) if self.settings else "")


CPU_IMAGE_BATCH_SIZE = 64
"""The CPU image recipe's batch where a task's ``cpu_image_recipe`` names none."""

PRIVILEGED_TRUNK = (("trunk_pretrain_steps", "1000"), ("frozen_backbone", "true"))
"""The image trunk every measured CPU image recipe took (issue #25: it beat the conv trunk trained with
the policy on PushT, ThreadNeedle and CloseBox): pretrained on the demo frames to regress
``environment_state``, then frozen, so that its maps of the demo frames are cached."""


@dataclass(frozen=True)
class TaskSpec:
    """Static facts about one task.

    Everything the demo generator, the trainer and the evaluator need to know about a task
    without building its environment lives here.
    """

    name: str
    family: str
    env_entry_point: str
    """``"module:Class"`` of the Gymnasium environment."""
    expert_entry_point: str
    """``"module:Class"`` of the scripted expert (an :class:`~vita_bench.envs.expert.Expert`)."""
    action_dim: int
    state_dim: int
    """Dimension of ``obs["agent_pos"]``."""
    env_state_dim: int
    """Dimension of ``obs["environment_state"]``."""
    fps: float
    """Policy (environment step) rate in Hz."""
    max_episode_steps: int
    camera: str
    """Default camera: the key of ``obs["pixels"]`` that policies see."""
    image_size: tuple[int, int]
    """Default (height, width) of the camera image."""
    paper_demos: int
    """Number of demonstrations the VITA paper trains on."""
    default_train_steps: int
    """Training budget used when ``vita-bench eval`` has to train a checkpoint itself."""
    crop_shape: tuple[int, int] | None = None
    """Random-crop size for image policies; default 87.5% of each side (PushT: 96 -> 84)."""
    cpu_image_size: tuple[int, int] | None = None
    """Camera size of the family's CPU image recipe (``--preset cpu``); ``None``: ``image_size``."""
    cpu_image_recipe: CpuRecipe | None = None
    """The CPU image recipe (``--preset cpu`` with images; its budget also under ``cpu-pretrained`` and
    ``cpu-privileged``); ``None``: ``default_train_steps`` at batch :data:`CPU_IMAGE_BATCH_SIZE` on the
    paper's demos, with :data:`PRIVILEGED_TRUNK`."""
    cpu_state_recipe: CpuRecipe | None = None
    """The CPU state recipe; ``None``: ``default_train_steps``, batch 128, ``paper_demos``, no settings."""
    action_reference: tuple[int, ...] | None = None
    """For each action dimension, the index of ``agent_pos`` it commands (an absolute joint or position
    target), so that a chunk can be learned relative to the observed proprio (the policy field
    ``action_frame="relative"``); ``None``: the actions are not targets of the proprio (robomimic's
    OSC deltas), and the relative frame is refused."""
    extra_metrics: tuple[str, ...] = ()
    """Per-step ``info`` keys whose episode maximum the evaluator reports (e.g. ``coverage``)."""
    store_info_keys: tuple[str, ...] = ()
    """Per-step ``info`` keys the demo store keeps beside the observation (PushT: ``state``)."""
    scene_cameras: tuple[str, ...] = ()
    """Every camera of the scene, in the model's order (``demos --cameras all``); empty: ``camera`` only."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    env_revision: int = 0
    """Revision of the environment's episode rules, bumped by a change that alters what an RL run
    trains on (rewards, where episodes end) but neither the demos nor the success measured. RL runs
    carry it in their identity (revision 0 is left out, so their older ids stand); imitation runs
    train on the same demos, so theirs do not."""

    def __post_init__(self) -> None:
        ref = self.action_reference
        if ref is not None and (len(ref) != self.action_dim or not all(0 <= i < self.state_dim for i in ref)):
            raise ValueError(f"task {self.name}: action_reference needs one agent_pos index (0-{self.state_dim - 1}) "
                             f"per action dimension ({self.action_dim}), got {ref}")

    @property
    def state_recipe(self) -> CpuRecipe:
        """What ``--preset cpu`` with state observations trains: ``cpu_state_recipe``, else the
        default budget at batch 128 on the paper's demos."""
        return self.cpu_state_recipe or CpuRecipe(self.default_train_steps, 128)

    @property
    def image_recipe(self) -> CpuRecipe:
        """What ``--preset cpu`` with images trains: ``cpu_image_recipe``, else the default budget at
        batch :data:`CPU_IMAGE_BATCH_SIZE` on the paper's demos with the privileged trunk."""
        return self.cpu_image_recipe or CpuRecipe(self.default_train_steps, CPU_IMAGE_BATCH_SIZE,
                                                  settings=PRIVILEGED_TRUNK)

    def recipe(self, obs_mode: str) -> CpuRecipe:
        return self.image_recipe if obs_mode == "image" else self.state_recipe

    @property
    def cameras(self) -> tuple[str, ...]:
        """The cameras ``vita-bench demos --cameras`` can record: the scene's, or the default one alone."""
        return self.scene_cameras or (self.camera,)

    @property
    def policy_crop_shape(self) -> tuple[int, int]:
        return self.crop_shape or (round(0.875 * self.image_size[0]), round(0.875 * self.image_size[1]))

    def camera_size(self, setting: tuple[int, int] | str | None = None) -> tuple[int, int]:
        """The rendered size for a config's ``image_size``: ``native``/``None``, ``cpu`` or (h, w)."""
        if setting is None or setting == "native":
            return self.image_size
        if setting == "cpu":
            return self.cpu_image_size or self.image_size
        return (int(setting[0]), int(setting[1]))

    def crop_for(self, size: tuple[int, int]) -> tuple[int, int]:
        """The policy's crop at camera size ``size``: the native crop's share of each side."""
        if tuple(size) == self.image_size:
            return self.policy_crop_shape
        (ch, cw), (h, w) = self.policy_crop_shape, self.image_size
        return (round(size[0] * ch / h), round(size[1] * cw / w))

    @property
    def gym_id(self) -> str:
        return f"vita_bench/{self.name}-v0"
