"""Rendering of RABBIT on the stones through MuJoCo, and video files.

Headless machines: set ``MUJOCO_GL=egl`` before MuJoCo is imported (``export
MUJOCO_GL=egl``, or ``os.environ.setdefault("MUJOCO_GL", "egl")`` at the top of a
script). ``MUJOCO_GL=osmesa`` needs the system's OSMesa library; without ``MUJOCO_GL``
MuJoCo tries GLFW, which needs a display.

* ``"rgb_array"``: :class:`mujoco.Renderer` (offscreen) through the world's tracking
  camera; returns ``(height, width, 3)`` uint8 frames.
* ``"human"``: MuJoCo's passive viewer window, synchronized on each call and paced to
  real time. Without a display (Linux with neither ``DISPLAY`` nor ``WAYLAND_DISPLAY``)
  it draws nothing: one :class:`HeadlessWarning` on the first frame, then every call
  returns None at once.

Why ``"human"`` degrades rather than raising, and stays advertised in the environment's
``metadata["render_modes"]`` on every machine: the metadata is the class's, read by
Gymnasium's registry and wrappers before any environment exists, and Gymnasium's own
MuJoCo environments declare ``"human"`` whatever the machine, so a list that changed
with the display would make one environment id mean different things on a laptop and
on a cluster node. With a fixed list, Gymnasium's ``check_env`` (which re-makes the
environment in every declared mode and renders) passes headless, and a script written
on a desktop (``render_mode="human"``) still runs headless, its frames dropped, with a
warning that says so; the window cannot be opened without a display in any case, and
MuJoCo's GLFW start-up ends the whole process there instead of raising.
"""

from __future__ import annotations

import importlib
import itertools
import os
import sys
import time
import warnings
from collections.abc import Iterable
from pathlib import Path

import mujoco
import numpy as np

RENDER_MODES = ("human", "rgb_array")


class HeadlessWarning(UserWarning):
    """``render_mode="human"`` without a display: the frames are dropped."""


def has_display() -> bool:
    """Whether a window can open: not on Linux without ``DISPLAY`` or ``WAYLAND_DISPLAY``."""
    return not sys.platform.startswith("linux") or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class SceneRenderer:
    """Draws an MjData of a model from a fixed (tracking) camera.

    Args:
        model: the model to draw (the world of :mod:`stepstone_gym.envs.world`).
        render_mode: ``"rgb_array"`` or ``"human"``.
        width, height: image size, pixels (``"rgb_array"``).
        camera: id of the camera to draw from.
        frame_time: simulated seconds between two frames, s (paces ``"human"``).
    """

    def __init__(
        self, model: mujoco.MjModel, render_mode: str, width: int, height: int, camera: int,
        frame_time: float,
    ) -> None:
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}")
        self.model = model
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.camera = int(camera)
        self.frame_time = float(frame_time)
        self._renderer: mujoco.Renderer | None = None
        self._viewer = None
        self._last_sync = 0.0
        self._headless = False

    @property
    def draws(self) -> bool:
        """False once ``"human"`` found no display: :meth:`render` then does nothing."""
        return not self._headless

    def render(self, data: mujoco.MjData) -> np.ndarray | None:
        """Draw ``data`` (its derived quantities must be current, e.g. after mj_forward).

        Returns:
            The frame, (height, width, 3) uint8, for ``"rgb_array"``; None for
            ``"human"``.

        Warns:
            HeadlessWarning: on the first ``"human"`` frame without a display (see the
                module docstring); nothing is drawn then or later.
        """
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            self._renderer.update_scene(data, camera=self.camera)
            return self._renderer.render()
        if self._headless:
            return None
        if self._viewer is None:
            # Without a display MuJoCo's GLFW start-up ends the whole process, not with
            # an exception: check first.
            if not has_display():
                self._headless = True
                warnings.warn("render_mode='human' without a display (DISPLAY is not "
                              "set): nothing is drawn; for frames headless use "
                              "render_mode='rgb_array' with MUJOCO_GL=egl",
                              HeadlessWarning, stacklevel=3)
                return None
            viewer = importlib.import_module("mujoco.viewer")
            self._viewer = viewer.launch_passive(
                self.model, data, show_left_ui=False, show_right_ui=False
            )
            self._viewer.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            self._viewer.cam.fixedcamid = self.camera
        wait = self._last_sync + self.frame_time - time.perf_counter()
        if wait > 0.0:
            time.sleep(wait)
        self._viewer.sync()
        self._last_sync = time.perf_counter()
        return None

    def close(self) -> None:
        """Release the OpenGL context or the window."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def annotate(frame: np.ndarray, lines: Iterable[str]) -> np.ndarray:
    """A frame with text lines drawn in its top-left corner (white on a dark band).

    Args:
        frame: (height, width, 3) uint8 image.
        lines: the caption, one string per line.

    Returns:
        A new (height, width, 3) uint8 image.
    """
    from PIL import Image, ImageDraw  # matplotlib's dependency: always installed

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    lines = list(lines)
    line_height = 12
    # PIL rectangles include their end row: the band is rows [0, 6 + 12 n).
    draw.rectangle((0, 0, image.width - 1, 5 + line_height * len(lines)), fill=(20, 20, 20))
    for k, line in enumerate(lines):
        draw.text((6, 3 + line_height * k), line, fill=(255, 255, 255))
    return np.asarray(image)


def write_video(frames: Iterable[np.ndarray], path: str | Path, fps: float) -> Path:
    """Encode RGB frames into a video file (the format follows the suffix, e.g. ``.mp4``).

    Needs ``imageio`` with ``imageio-ffmpeg`` (``pip install stepstone-gym[video]``).

    Args:
        frames: (height, width, 3) uint8 images, all of one size.
        path: output file.
        fps: frames per second of the video (> 0). The environment renders one frame
            per 1 ms tick; for a real-time video of it pass e.g. every 33rd frame at
            30 fps.

    Returns:
        The path written.

    Raises:
        ValueError: on no frames, a bad frame or a non-positive fps.
        ImportError: when imageio is missing.
    """
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    try:
        import imageio.v2 as imageio
    except ImportError as err:
        raise ImportError("write_video needs imageio and imageio-ffmpeg: "
                          "pip install 'stepstone-gym[video]'") from err
    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        raise ValueError("write_video needs at least one frame")
    path = Path(path)
    shape = np.shape(first)
    with imageio.get_writer(path, fps=fps, macro_block_size=1) as writer:
        for i, frame in enumerate(itertools.chain([first], frames)):
            frame = np.asarray(frame)
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
                raise ValueError(f"frame {i} must be (height, width, 3) uint8, got "
                                 f"{frame.shape} {frame.dtype}")
            if frame.shape != shape:
                raise ValueError(f"frame {i} has shape {frame.shape}, frame 0 had {shape}")
            writer.append_data(frame)
    return path
