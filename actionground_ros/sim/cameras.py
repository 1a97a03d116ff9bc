"""Offscreen camera rendering of the pick-and-place scene (ROS-free).

The scene's cameras (:data:`~actionground_ros.sim.scene.CAMERAS`: ``front``, ``wrist``) are
rendered on the CPU through MuJoCo's OpenGL renderer. Headless, that needs an offscreen GL:
``MUJOCO_GL=egl`` with Mesa's EGL (Debian ``libegl1`` + ``libegl-mesa0`` + ``libgl1-mesa-dri``,
llvmpipe on the CPU; :func:`ensure_gl_backend` picks it when nothing is set), else
``osmesa`` (``libosmesa6``). MuJoCo reads ``MUJOCO_GL`` when it is first imported, so call
:func:`ensure_gl_backend` before anything imports ``mujoco``.

The renderer keeps its own ``MjData``: a frame is drawn from a snapshot of the joint
positions (:meth:`CameraRig.snapshot`, microseconds, taken by the physics loop), so the
physics loop never waits for the GL (tens of milliseconds a frame on llvmpipe).
"""

from __future__ import annotations

import contextlib
import ctypes.util
import math
import os
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

GL_BACKENDS = ("egl", "osmesa", "glfw")


def ensure_gl_backend() -> str:
    """Set ``MUJOCO_GL`` for headless rendering when the environment has not (egl when
    Mesa's EGL is installed, else osmesa); returns the backend in force."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    backend = "egl" if ctypes.util.find_library("EGL") else "osmesa"
    os.environ["MUJOCO_GL"] = backend
    # PyOpenGL must use the same platform as MuJoCo's context.
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a MuJoCo camera at one image size (ROS ``CameraInfo`` convention:
    pixel centres at integer coordinates, principal point at the image centre).

    Attributes:
        width, height: image size [px].
        fx, fy: focal lengths [px]; MuJoCo's ``fovy`` is the vertical field of view, its pixels
            are square: ``fy = fx = (height / 2) / tan(fovy / 2)``.
        cx, cy: principal point [px], ``((width - 1) / 2, (height - 1) / 2)``.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def k(self) -> list:
        """Row-major 3x3 camera matrix (``CameraInfo.k``)."""
        return [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]

    @property
    def p(self) -> list:
        """Row-major 3x4 projection matrix (``CameraInfo.p``; monocular: no translation)."""
        return [self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0]


def intrinsics(fovy_deg: float, width: int, height: int) -> CameraIntrinsics:
    """Intrinsics of a camera of vertical field of view ``fovy_deg`` [deg] at ``width`` x ``height``."""
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2.0)
    return CameraIntrinsics(int(width), int(height), f, f, (width - 1) / 2.0, (height - 1) / 2.0)


class CameraRig:
    """Renders named cameras of a :class:`~actionground_ros.sim.scene.PickPlaceSim`.

    Create, use and close it on one thread (the GL context belongs to the thread that made it).

    Args:
        sim: the scene (its ``model`` is shared; only read here).
        cameras: names without the ``_camera`` suffix, e.g. ``("front", "wrist")``.
        width, height: image size [px], at most the scene's offscreen buffer
            (:data:`~actionground_ros.sim.scene.MAX_CAMERA_SIZE`).

    Raises:
        ValueError: an unknown camera or a size out of range (the message lists the choices).
    """

    def __init__(self, sim, cameras: Sequence[str], width: int, height: int):
        import mujoco

        self._mujoco = mujoco
        m = sim.model
        known = [m.camera(i).name.removesuffix("_camera") for i in range(m.ncam)]
        bad = [c for c in cameras if c not in known]
        if bad:
            raise ValueError(f"cameras {bad} are not in the scene; choose from {known}")
        max_w, max_h = int(m.vis.global_.offwidth), int(m.vis.global_.offheight)
        if not (1 <= width <= max_w and 1 <= height <= max_h):
            raise ValueError(f"camera size {width}x{height} px: must be within 1..{max_w} x 1..{max_h}")
        self.model = m
        self.names = tuple(cameras)
        self.ids = {c: m.camera(f"{c}_camera").id for c in cameras}
        self.width, self.height = int(width), int(height)
        self.data = mujoco.MjData(m)
        self._renderer = mujoco.Renderer(m, height=self.height, width=self.width)
        # Sites are markers for the code (the EE site is a red ball, like the cube): not in the images.
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0

    def intrinsics(self, camera: str) -> CameraIntrinsics:
        """The intrinsics of ``camera`` at this rig's image size (from the model's ``cam_fovy``)."""
        return intrinsics(float(self.model.cam_fovy[self.ids[camera]]), self.width, self.height)

    @staticmethod
    def snapshot(sim) -> np.ndarray:
        """What a frame is drawn from: the scene's generalised positions (copy, (nq,))."""
        return sim.data.qpos.copy()

    def pose(self, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """World position [m] (3,) and rotation (3, 3) (columns: camera x, y, z; it looks along -z)
        of ``camera`` at the last :meth:`render`."""
        i = self.ids[camera]
        return self.data.cam_xpos[i].copy(), self.data.cam_xmat[i].reshape(3, 3).copy()

    def render(self, qpos: np.ndarray, cameras: Optional[Sequence[str]] = None, lock=None) -> dict:
        """RGB images of the scene at ``qpos`` (a :meth:`snapshot`).

        Args:
            lock: held while the model is read (kinematics, scene update: microseconds), not
                while the GL draws; the physics loop's lock, because a reset moves static
                bodies in the shared model.

        Returns:
            ``{camera: uint8 array (height, width, 3)}``, row 0 at the top.
        """
        mj = self._mujoco
        out = {}
        for c in cameras or self.names:
            with lock if lock is not None else contextlib.nullcontext():
                self.data.qpos[:] = qpos
                mj.mj_kinematics(self.model, self.data)
                mj.mj_camlight(self.model, self.data)
                self._renderer.update_scene(self.data, camera=self.ids[c], scene_option=self._option)
            out[c] = self._renderer.render().copy()
        return out

    def close(self) -> None:
        self._renderer.close()


def offscreen_gl_error() -> Optional[str]:
    """None when MuJoCo can render offscreen in this process, else why not and what to install."""
    try:
        import mujoco

        m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
        r = mujoco.Renderer(m, height=8, width=8)
        r.update_scene(mujoco.MjData(m))
        r.render()
        r.close()
    except Exception as exc:
        return (f"{type(exc).__name__}: {exc} (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}; install Mesa's EGL: "
                f"apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri)")
    return None
