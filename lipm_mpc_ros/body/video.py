"""A video of a body walk: MuJoCo's offscreen renderer, headless, a camera following the robot, an MP4 file.

:class:`BodyRenderer` draws a :class:`~lipm_mpc_ros.body.model.Body` built with
``visual=True`` (the URDF's shapes kept, :mod:`.model`) from a tracking camera
that looks at the robot's CoM, low-passed so that the picture does not shake
with each step, from a distance proportional to the preset's CoM height (G1
and TALOS fill the frame alike). :class:`VideoRecorder` is the walk's
``on_tick`` (:func:`~lipm_mpc_ros.body.walk.walk_body`): one frame every
``round(1 / (fps × control_period))`` ticks, so the video plays in real time
(30 fps asked at 10 ms ticks: a frame every 3 ticks, 33.3 fps), encoded to
H.264 by ``imageio`` with the ffmpeg binary of ``imageio-ffmpeg`` (no system
ffmpeg).

Headless: the OpenGL context is created here from the backend ``MUJOCO_GL``
names (``egl`` when unset: Mesa's EGL renders on the CPU, no GPU and no
display needed; ``osmesa`` needs Debian's ``libosmesa6``; ``glfw`` a display),
whatever backend ``mujoco`` chose when it was first imported. Rendering a
320 × 240 frame costs about 20-40 ms on this 2-core machine under load (the
first one 1-3 s: the context and the meshes' upload).
"""

from __future__ import annotations

import importlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..exceptions import LipmMpcError
from ..settings import setting
from .model import FLOOR_GROUP, ROBOT_GROUP, SOLE_GROUP, Body

#: Headless default of ``MUJOCO_GL``.
DEFAULT_BACKEND: str = "egl"
#: What a machine without rendering needs (Debian 12 package names), for the error message.
HEADLESS_HINT: str = ("headless rendering needs Mesa's EGL (Debian: apt-get install libegl1 libegl-mesa0 libgl1"
                      " libgl1-mesa-dri) with MUJOCO_GL=egl, or libosmesa6 with MUJOCO_GL=osmesa")


class VideoError(LipmMpcError):
    """The video cannot be rendered or written (one line, naming the cause)."""


@dataclass(frozen=True)
class VideoSettings:
    """Picture and camera of a body walk's video."""

    width: int = setting(320, "Frame width (a multiple of 16 keeps the encoder from resizing)", "px", 16, 1280)
    height: int = setting(240, "Frame height (a multiple of 16 keeps the encoder from resizing)", "px", 16, 720)
    fps: float = setting(30.0, "Frames per second asked; a frame every round(1 / (fps control_period)) ticks, so"
                         " the video plays in real time at 1 / (that many ticks)", "1/s", 1.0, 100.0)
    distance: float = setting(3.2, "Camera distance from the CoM, in preset CoM heights (G1: 2.1 m, TALOS: 2.7 m)",
                              "", 0.5, 50.0)
    azimuth: float = setting(135.0, "Camera azimuth about the vertical (0: looking along +x; 90: along +y)", "deg",
                             -360.0, 360.0)
    elevation: float = setting(-12.0, "Camera elevation (negative: looking down)", "deg", -89.0, 89.0)
    follow: float = setting(0.4, "Time constant of the camera's follow of the CoM (0: rigidly on it)", "s", 0.0,
                            10.0)
    quality: int = setting(6, "Encoder quality, imageio's scale (10: best, larger files)", "", 1, 10)


def gl_context(width: int, height: int):
    """An OpenGL context (made current) of the ``MUJOCO_GL`` backend (default :data:`DEFAULT_BACKEND`).

    Raises:
        VideoError: if the backend is unknown or cannot create a context here.
    """
    backend = os.environ.get("MUJOCO_GL", "").strip().lower() or DEFAULT_BACKEND
    if backend not in ("egl", "osmesa", "glfw"):
        raise VideoError(f"MUJOCO_GL={backend!r}: cannot render (expected egl, osmesa or glfw; {HEADLESS_HINT})")
    try:
        context = importlib.import_module(f"mujoco.{backend}").GLContext(width, height)
        context.make_current()
    except Exception as error:  # the backend's libraries missing, no device, no display: all one line
        message = " ".join(str(error).split()) or type(error).__name__
        raise VideoError(f"cannot create an OpenGL context with MUJOCO_GL={backend}: {message} ({HEADLESS_HINT})"
                         ) from None
    return context


class BodyRenderer:
    """Offscreen pictures of ``body`` (built with ``visual=True``) from a camera following its CoM.

    Args:
        body: The body (its model and data are read, never changed).
        settings: Picture and camera.
    """

    def __init__(self, body: Body, settings: VideoSettings | None = None) -> None:
        self.body = body
        self.settings = s = settings or VideoSettings()
        model = body.model
        if s.width > model.vis.global_.offwidth or s.height > model.vis.global_.offheight:
            raise VideoError(f"a {s.width} x {s.height} frame is larger than the model's offscreen buffer"
                             f" ({model.vis.global_.offwidth} x {model.vis.global_.offheight})")
        if not any(model.geom_group[g] == ROBOT_GROUP for g in range(model.ngeom)):
            raise VideoError(f"{body.preset.name}: the body has no shapes to draw (build it with visual=True)")
        self._context = gl_context(s.width, s.height)
        self._mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr)
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 4 * model.ngeom))
        self._viewport = mujoco.MjrRect(0, 0, s.width, s.height)
        self._pixels = np.empty((s.height, s.width, 3), dtype=np.uint8)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance = s.distance * body.preset.com_height
        self.camera.azimuth, self.camera.elevation = s.azimuth, s.elevation
        self._target: np.ndarray | None = None  # set on the CoM at the first picture

    def follow(self, dt: float) -> None:
        """Move the camera's target towards the body's CoM (x, y; at 0.9 CoM heights), low-passed over ``dt`` s."""
        com = self.body.data.subtree_com[self.body.base]
        target = np.array([com[0], com[1], 0.9 * self.body.preset.com_height])
        tau = self.settings.follow
        if self._target is None or tau <= 0.0:
            self._target = target
        else:
            self._target = self._target + (1.0 - math.exp(-dt / tau)) * (target - self._target)
        self.camera.lookat[:] = self._target

    def render(self, robot: bool = True) -> np.ndarray:
        """The picture (height, width, 3) uint8 of the body now (``robot=False``: the floor alone, same camera)."""
        if self._target is None:
            self.follow(0.0)
        option = mujoco.MjvOption()
        option.geomgroup[:] = 0
        option.geomgroup[FLOOR_GROUP] = 1
        if robot:
            option.geomgroup[ROBOT_GROUP] = option.geomgroup[SOLE_GROUP] = 1
        self._context.make_current()
        mujoco.mjv_updateScene(self.body.model, self.body.data, option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._mjr)
        mujoco.mjr_readPixels(self._pixels, None, self._viewport, self._mjr)
        return np.flipud(self._pixels).copy()  # OpenGL's rows start at the bottom

    def close(self) -> None:
        """Free the OpenGL resources (idempotent)."""
        if self._mjr is not None:
            self._context.make_current()
            self._mjr.free()
            self._mjr = None
            self._context.free()


class VideoRecorder:
    """The ``on_tick`` of a walk that writes its video to ``path`` (MP4, H.264).

    Args:
        path: The output file.
        body: The walking body (``visual=True``).
        control_period: The walk's tick, s.
        settings: Picture, camera and frame rate.

    Attributes:
        frames: Frames written so far.
        fps: The video's frame rate, 1 / (ticks per frame × control_period).

    Raises:
        VideoError: if it cannot render (:func:`gl_context`) or the file cannot be opened.
    """

    def __init__(self, path: str | Path, body: Body, control_period: float,
                 settings: VideoSettings | None = None) -> None:
        import imageio.v2 as imageio  # the encoder only when a video is asked for

        self.settings = s = settings or VideoSettings()
        self.stride = max(1, int(round(1.0 / (s.fps * control_period))))
        self.fps = 1.0 / (self.stride * control_period)
        self.dt = control_period
        self.renderer = BodyRenderer(body, s)
        self.path = Path(path)
        try:
            self._writer = imageio.get_writer(str(self.path), format="FFMPEG", mode="I", fps=self.fps,
                                              codec="libx264", quality=s.quality, macro_block_size=16,
                                              ffmpeg_log_level="error")
        except Exception as error:  # no ffmpeg binary, a path it cannot write
            self.renderer.close()
            raise VideoError(f"cannot write {path}: {' '.join(str(error).split())}") from None
        self.frames = 0
        self._ticks = 0

    def frame(self) -> None:
        """Render the body now and append the frame."""
        self._writer.append_data(self.renderer.render())
        self.frames += 1

    def __call__(self, loop) -> None:
        """After each tick of :class:`~lipm_mpc_ros.body.walk.BodyLoop`: a frame after the first tick, then every
        :attr:`stride` ticks."""
        if self._ticks > 0:
            self.renderer.follow(self.dt)
        if self._ticks % self.stride == 0:
            self.frame()
        self._ticks += 1

    def close(self) -> None:
        """Finish the file and free the renderer (idempotent)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        self.renderer.close()


def walk_with_video(path: str | Path, plan, preset, settings=None, video: VideoSettings | None = None, on_tick=None,
                    **walk_options):
    """:func:`~lipm_mpc_ros.body.walk.walk_body` on a body built with ``visual=True``, recording its video to
    ``path``; the walk (:class:`~lipm_mpc_ros.body.walk.BodyWalk`) and the recorder (``frames``, ``fps``).

    The walk is the one :func:`~lipm_mpc_ros.body.walk.walk_body` walks without a video: the URDF's shapes touch
    nothing and weigh nothing (:mod:`.model`).

    Raises:
        VideoError: if it cannot render or write the file (nothing is walked then).
    """
    from .walk import walk_body

    settings = settings or preset.controller_settings()
    body = Body(preset, visual=True)
    recorder = VideoRecorder(path, body, settings.control_period, video)

    def tick(loop) -> None:
        recorder(loop)
        if on_tick is not None:
            on_tick(loop)

    try:
        result = walk_body(plan, preset, settings, body=body, on_tick=tick, **walk_options)
    finally:
        recorder.close()
    return result, recorder
