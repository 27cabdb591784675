"""Camera options of the MuJoCo tasks (AV-ALOHA, Robomimic, CloseBox), parsed one way.

Every MuJoCo task takes ``render_pixels``, ``image_size``, ``cameras`` and ``render_mode``; with
``render_pixels`` the observation carries ``pixels = {camera: HxWx3 uint8}`` for each camera.
The renderer is created on the first image, so state-only environments never open a GL context.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from vita_bench.envs.mujoco_render import fast_renderer, offscreen_renderer
from vita_bench.envs.validation import check_image_size


class CameraObservations:
    """Mixin for :class:`gymnasium.Env` subclasses that render MuJoCo cameras."""

    default_camera: str = ""
    """Camera of ``render()`` when ``cameras`` is empty."""
    fast_rendering: bool = True
    """Render without shadows, reflections and multisampling (see :func:`fast_renderer`)."""
    hidden_geom_groups: tuple[int, ...] = ()

    def _setup_cameras(
        self,
        model,
        data,
        *,
        render_pixels: bool,
        image_size: tuple[int, int],
        cameras: tuple[str, ...] | list[str],
        render_mode: str | None,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_pixels = bool(render_pixels)
        self.image_size = check_image_size(image_size, getattr(self, "task_name", "") or type(self).__name__)
        self.cameras = tuple(cameras)
        self.render_mode = render_mode
        valid = [model.camera(i).name for i in range(model.ncam)]
        for cam in self.cameras:
            if cam not in valid:
                raise ValueError(f"unknown camera {cam!r}; valid cameras: {', '.join(valid)}")
        self._camera_model, self._camera_data = model, data
        self._renderer = None
        self._scene_option = None

    def pixels_space(self) -> dict[str, spaces.Space]:
        """``{"pixels": Dict}`` with one image box per camera, or ``{}`` without ``render_pixels``."""
        if not self.render_pixels:
            return {}
        h, w = self.image_size
        return {"pixels": spaces.Dict({c: spaces.Box(0, 255, (h, w, 3), np.uint8) for c in self.cameras})}

    def pixels_obs(self) -> dict[str, Any]:
        """The ``pixels`` entry of the observation (``{}`` without ``render_pixels``)."""
        if not self.render_pixels:
            return {}
        return {"pixels": {c: self.render_camera(c) for c in self.cameras}}

    def render_camera(self, camera: str) -> np.ndarray:
        """An upright HxWx3 uint8 image from ``camera`` at ``image_size``."""
        if self._renderer is None:
            h, w = self.image_size
            if self.fast_rendering:
                self._renderer, self._scene_option = fast_renderer(
                    self._camera_model, h, w, hide_groups=self.hidden_geom_groups
                )
            else:
                self._renderer = offscreen_renderer(self._camera_model, h, w)
        self._renderer.update_scene(self._camera_data, camera=camera, scene_option=self._scene_option)
        return self._renderer.render().copy()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.render_camera(self.cameras[0] if self.cameras else self.default_camera)

    def close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
