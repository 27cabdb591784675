"""Offscreen MuJoCo renderers for every MuJoCo task (AV-ALOHA, Robomimic, CloseBox).

Two process-wide hazards are handled here, once:

- Mesa's EGL driver (llvmpipe, ``MUJOCO_GL=egl``) and triton each load their own LLVM. Loading
  triton after Mesa segfaults the process, and torch imports triton lazily (``torch._dynamo``,
  e.g. on the first forward under a dispatch mode, as the memory measurement does). So triton,
  when installed, is imported before the first GL context: in that order both work.
- An EGL context freed late, by the garbage collector at exit, prints an ``EGLError`` traceback,
  so renderers still open at interpreter exit are closed by an ``atexit`` hook.

:func:`fast_renderer` also turns off what software OpenGL pays for per frame: shadow and
reflection passes, offscreen multisampling, skybox, fog and haze. Geometry, materials, textures
and lighting are unchanged, so the image carries the same information. Images come out upright
(``mujoco.Renderer`` flips the OpenGL framebuffer).
"""

from __future__ import annotations

import atexit
import importlib.util
import weakref

_LIVE: weakref.WeakSet = weakref.WeakSet()
_FIRST_RENDERER = True


def offscreen_renderer(model, height: int, width: int):
    """A :class:`mujoco.Renderer` of ``height`` x ``width`` that is closed at exit if still open."""
    import mujoco

    global _FIRST_RENDERER
    if _FIRST_RENDERER and importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401  (must precede Mesa's LLVM, see the module docstring)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    renderer = mujoco.Renderer(model, height=height, width=width)
    _LIVE.add(renderer)
    if _FIRST_RENDERER:
        # after the first context, so after mujoco's EGL module registered its own exit hook:
        # atexit runs hooks last-in first-out, so the renderers close while the display exists
        atexit.register(_close_all)
        _FIRST_RENDERER = False
    return renderer


def fast_renderer(model, height: int, width: int, hide_groups: tuple[int, ...] = ()):
    """An :func:`offscreen_renderer` with shadows, reflections, multisampling etc. off.

    Returns ``(renderer, scene_option)``; geom groups in ``hide_groups`` are not drawn.
    """
    import mujoco

    model.vis.quality.offsamples = 0
    renderer = offscreen_renderer(model, height, width)
    flags = renderer.scene.flags
    for flag in (
        mujoco.mjtRndFlag.mjRND_SHADOW,
        mujoco.mjtRndFlag.mjRND_REFLECTION,
        mujoco.mjtRndFlag.mjRND_SKYBOX,
        mujoco.mjtRndFlag.mjRND_FOG,
        mujoco.mjtRndFlag.mjRND_HAZE,
    ):
        flags[flag] = 0
    option = mujoco.MjvOption()
    for g in hide_groups:
        option.geomgroup[g] = 0
    return renderer, option


def _close_all() -> None:
    for renderer in list(_LIVE):
        try:
            renderer.close()
        except Exception:  # pragma: no cover - best effort at exit
            pass
