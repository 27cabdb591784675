"""The base of the MuJoCo tasks with their own model (AV-ALOHA, CloseBox).

:class:`MujocoEnv` owns the compiled model and its data, steps the physics ``n_substeps`` times
per control tick, runs the seeded reset (``mj_resetData``, the task's :meth:`reset_model`,
``mj_forward``), writes whole states (:meth:`set_state`) and renders its cameras
(:class:`~vita_bench.envs.cameras.CameraObservations`).  A subclass supplies what is specific
to it: :meth:`reset_model`, :meth:`observe`, :meth:`evaluate` and ``step``, which returns through
:meth:`step_result`.  The shape follows Gymnasium's ``MujocoEnv``; Robomimic is left out
(robosuite owns its simulation).

When a position, velocity or acceleration blows up (``Nan, Inf or huge value in QACC``), MuJoCo
resets the whole simulation to the model's rest pose and goes on stepping; what follows is no
longer the episode that was started. :meth:`step_result` therefore ends such an episode
(``truncated``) and says so in ``info["physics_unstable"]``; the evaluator counts those episodes.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from vita_bench.envs.cameras import CameraObservations
from vita_bench.envs.validation import check_action, check_reset_options, check_vector

# The warnings whose check calls mj_resetData inside mj_step (their counts restart at each reset).
SIMULATION_RESET_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC,
)


class MujocoEnv(CameraObservations, gym.Env):
    """A Gymnasium environment over one :class:`mujoco.MjModel`.

    ``task_name`` prefixes the messages of bad inputs; the camera options are those of
    :class:`~vita_bench.envs.cameras.CameraObservations`.
    """

    task_name: str = ""

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        n_substeps: int,
        render_pixels: bool,
        image_size: tuple[int, int],
        cameras: tuple[str, ...] | list[str],
        render_mode: str | None,
    ):
        self.model = model
        self.data = mujoco.MjData(model)
        self.n_substeps = int(n_substeps)
        self._setup_cameras(
            model, self.data, render_pixels=render_pixels, image_size=image_size, cameras=cameras,
            render_mode=render_mode,
        )

    @property
    def dt(self) -> float:
        """Seconds of simulated time per control tick."""
        return self.model.opt.timestep * self.n_substeps

    # -- what a task supplies ------------------------------------------------------------------
    def reset_model(self) -> None:
        """Write the seeded start (``self.np_random``) into ``self.data`` (and the model's poses)."""
        raise NotImplementedError

    def observe(self) -> dict[str, Any]:
        """The observation of the current state."""
        raise NotImplementedError

    def evaluate(self) -> dict[str, Any]:
        """The ``info`` of the current state (with ``is_success``); updates any task progress."""
        raise NotImplementedError

    # -- shared machinery ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_reset_options(options, {}, self.task_name)  # these tasks take no options: refused, not ignored
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self.reset_model()
        mujoco.mj_forward(self.model, self.data)
        return self.observe(), {**self.evaluate(), "physics_unstable": False}

    @property
    def physics_unstable(self) -> bool:
        """Whether MuJoCo has reset the simulation for instability since this episode's reset."""
        return any(self.data.warning[w].number for w in SIMULATION_RESET_WARNINGS)

    def step_result(self, reward: float, terminated: bool, info: dict[str, Any]):
        """``step``'s five-tuple; an episode whose physics went unstable is truncated there."""
        unstable = self.physics_unstable
        return self.observe(), reward, terminated, unstable, {**info, "physics_unstable": unstable}

    def checked_action(self, action: Any) -> np.ndarray:
        """``action`` as float64 after the shape and finiteness checks (``ValueError`` otherwise)."""
        return check_action(action, self.action_space, self.task_name, dtype=np.float64)

    def do_simulation(self, ctrl: np.ndarray) -> None:
        """Hold the actuator controls ``ctrl`` for one control tick (``n_substeps`` physics steps)."""
        self.data.ctrl[:] = ctrl
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)

    def set_state(self, qpos: Any, qvel: Any | None = None) -> None:
        """Write the joint positions ``qpos`` (``model.nq``) and velocities ``qvel`` (``model.nv``,
        default zero) and recompute everything derived from them (``mj_forward``)."""
        qpos = check_vector(qpos, self.model.nq, "qpos", self.task_name)
        qvel = np.zeros(self.model.nv) if qvel is None else check_vector(qvel, self.model.nv, "qvel", self.task_name)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)

    def close(self) -> None:
        self.close_renderer()
