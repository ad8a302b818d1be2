"""Cheap camera frames for the Gymnasium layer.

One :class:`mujoco.Renderer` per environment, created lazily on the first frame (so an
environment built in a parent process and shipped to a vector-env worker gets its GL
context in the worker), reused for every camera and step. Settings that cost time in
Mesa's software rasteriser but change nothing the agent needs are off: multisampling
(``offsamples = 0``), shadows, reflections, skybox; collision geoms (group 0) and sites
are not drawn, only the visual groups. Frames come back upright (``mujoco.Renderer``
already flips OpenGL's bottom-up rows), uint8 HxWx3.
"""

from __future__ import annotations

import atexit
import os
import weakref

import mujoco
import numpy as np

__all__ = ["CameraRenderer", "ForkedAfterRenderingError", "check_not_forked_after_rendering"]

_OFF_FLAGS = (
    mujoco.mjtRndFlag.mjRND_SHADOW,
    mujoco.mjtRndFlag.mjRND_REFLECTION,
    mujoco.mjtRndFlag.mjRND_SKYBOX,
)
VISUAL_GEOM_GROUPS = (1, 2)


_LIVE: weakref.WeakSet[CameraRenderer] = weakref.WeakSet()


def _close_all() -> None:
    """Free every live renderer's GL context at interpreter exit.

    It must run before MuJoCo's own exit hook: the first ``mujoco.Renderer`` under EGL
    registers ``atexit.register(eglTerminate, display)``, and a context destroyed after
    that raises ``EGL_NOT_INITIALIZED`` (and MuJoCo's ``__del__`` retries it during
    teardown, when the EGL module is already gone: three tracebacks on stderr). atexit
    runs hooks last-registered first, so :meth:`CameraRenderer._ensure` (re-)registers
    this hook right after creating a renderer, i.e. after MuJoCo registered its own.
    """
    for r in list(_LIVE):
        r.close()


atexit.register(_close_all)


class ForkedAfterRenderingError(RuntimeError):
    """A process forked from one that had rendered tried to render (EGL would hang)."""


_RENDERED_IN: int | None = None  # the pid of the process whose renderers this module created


def check_not_forked_after_rendering() -> None:
    """:class:`ForkedAfterRenderingError` if this process is a ``fork()`` of one that had
    created a renderer; else records this process as the one that renders.

    EGL state does not survive ``fork()``: the child's first context then waits forever (no
    error, no timeout), which is what ``gym.vector.AsyncVectorEnv``'s default context on
    Linux (``fork``) does to a script that rendered before building the vector env. This
    fails at once instead, naming the fix."""
    global _RENDERED_IN
    pid = os.getpid()
    if _RENDERED_IN is not None and pid != _RENDERED_IN:
        raise ForkedAfterRenderingError(
            f"this process (pid {pid}) was forked from process {_RENDERED_IN} after that one rendered with "
            "EGL, and EGL cannot render in a forked child (it would hang): start the workers with "
            "gym.vector.AsyncVectorEnv(..., context='spawn') (or 'forkserver'), or build the vector env "
            "before anything renders")
    _RENDERED_IN = pid


class CameraRenderer:
    """Renders named model cameras of one ``MjModel``/``MjData`` pair.

    Under ``AsyncVectorEnv``, a parent process that has already rendered must start its
    workers with ``context="spawn"`` (or ``"forkserver"``): EGL contexts do not survive
    ``fork()``, and a forked child's first render raises :class:`ForkedAfterRenderingError`.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, height: int, width: int):
        self.model = model
        self.data = data
        self.height = height
        self.width = width
        self._renderer: mujoco.Renderer | None = None
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = 0
        for g in VISUAL_GEOM_GROUPS:
            self._option.geomgroup[g] = 1
        self._option.sitegroup[:] = 0
        self._camera_ids: dict[str, int] = {}
        _LIVE.add(self)

    def _ensure(self) -> mujoco.Renderer:
        if self._renderer is None:
            check_not_forked_after_rendering()
            self.model.vis.quality.offsamples = 0
            self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, self.width)
            self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, self.height)
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            # After the renderer, so that it runs before MuJoCo's eglTerminate (see _close_all).
            atexit.unregister(_close_all)
            atexit.register(_close_all)
        return self._renderer

    def camera_id(self, name: str) -> int:
        if name not in self._camera_ids:
            cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if cid < 0:
                raise ValueError(f"unknown camera {name!r}")
            self._camera_ids[name] = cid
        return self._camera_ids[name]

    def render(self, camera: str) -> np.ndarray:
        """One upright uint8 (height, width, 3) frame from ``camera``."""
        renderer = self._ensure()
        renderer.update_scene(self.data, camera=self.camera_id(camera), scene_option=self._option)
        for flag in _OFF_FLAGS:
            renderer.scene.flags[flag] = 0
        return renderer.render()  # a fresh array each call

    def upload_textures(self, texture_ids) -> None:
        """Send textures changed in the model to the GL context (a renderer made later reads
        the model's textures as they are then)."""
        if self._renderer is None:
            return
        gl = getattr(self._renderer, "_gl_context", None)
        if gl is not None:
            gl.make_current()
        for tid in sorted(texture_ids):
            mujoco.mjr_uploadTexture(self.model, self._renderer._mjr_context, int(tid))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        raise TypeError("CameraRenderer holds a GL context and cannot be pickled")
