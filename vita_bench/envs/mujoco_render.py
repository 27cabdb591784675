"""Fast offscreen MuJoCo rendering (used by the Robomimic and CloseBox tasks).

With software OpenGL (Mesa llvmpipe under ``MUJOCO_GL=egl``) the cost is per frame: shadow
passes, reflection passes and offscreen multisampling multiply it. The renderer here turns them
off (plus skybox, fog and haze); geometry, materials, textures and lighting are unchanged, so the
image carries the same information. Images come out upright (``mujoco.Renderer`` flips the
OpenGL framebuffer).

Renderers still open at interpreter exit are closed by an ``atexit`` hook: an EGL context freed
later, by the garbage collector, prints an ``EGLError`` traceback.
"""

from __future__ import annotations

import atexit
import weakref

_LIVE: "weakref.WeakSet" = weakref.WeakSet()
_HOOKED = False


def fast_renderer(model, height: int, width: int, hide_groups: tuple[int, ...] = ()):
    """A :class:`mujoco.Renderer` with shadows, reflections, multisampling etc. off.

    Returns ``(renderer, scene_option)``; geom groups in ``hide_groups`` are not drawn.
    """
    import mujoco

    model.vis.quality.offsamples = 0
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    renderer = mujoco.Renderer(model, height=height, width=width)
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
    _LIVE.add(renderer)
    global _HOOKED
    if not _HOOKED:
        # registered after mujoco's EGL module has registered its own exit hook (atexit runs
        # hooks last-in first-out), so the renderers are closed while the display still exists
        atexit.register(_close_all)
        _HOOKED = True
    return renderer, option


def _close_all() -> None:
    for renderer in list(_LIVE):
        try:
            renderer.close()
        except Exception:  # pragma: no cover - best effort at exit
            pass
