"""Offscreen video of a run with MuJoCo's renderer.

Needs an OpenGL back-end without a display: set ``MUJOCO_GL=egl`` (GPU or Mesa EGL; works on the
project machines) or ``MUJOCO_GL=osmesa`` (software; needs libOSMesa) before MuJoCo is imported.
``coreach run --video`` sets ``MUJOCO_GL=egl`` when the variable is unset.

Encoding: an ``.mp4`` is written by piping raw frames to ``ffmpeg`` (libx264): the one on the
PATH, or else the binary that the ``imageio-ffmpeg`` package ships (``pip install
coreach[video]``, part of the development set-up). Without either, or for a ``.gif`` path, an
animated GIF is written with Pillow instead (next to the requested path, suffix ``.gif``), and a
warning says so.
"""

from __future__ import annotations

import logging
import shutil
import subprocess
from pathlib import Path

import numpy as np

__all__ = ["VideoRecorder"]

_log = logging.getLogger(__name__)


def _ffmpeg() -> str | None:
    """Path of an ffmpeg executable: the PATH's, else imageio-ffmpeg's bundled one, else None."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except RuntimeError:  # the package is there but its binary is not
        return None


class VideoRecorder:
    """Collects frames of a MuJoCo scene at ``fps`` and writes them on :meth:`close`.

    Args:
        model: The ``mujoco.MjModel``.
        path: Requested output file (``.mp4`` or ``.gif``).
        fps: Frames per second of simulated time.
        width, height: Image size [px] (at most the model's offscreen buffer, 640 x 480 by default).
    """

    def __init__(self, model: object, path: str | Path, fps: float = 30.0, width: int = 640, height: int = 480) -> None:
        import mujoco

        self._mujoco = mujoco
        self.path = Path(path)
        self.fps = float(fps)
        self._renderer = mujoco.Renderer(model, height, width)
        # The cell's "overview" camera when the model has one, else a free camera from the side.
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "overview") >= 0:
            self._camera: object = "overview"
        else:
            cam = mujoco.MjvCamera()
            cam.lookat[:] = (0.6, 0.0, 0.3)
            cam.distance = 3.0
            cam.azimuth = 135.0
            cam.elevation = -20.0
            self._camera = cam
        self._frames: list[np.ndarray] = []
        self._next_t = 0.0

    def maybe_capture(self, t: float, data: object) -> None:
        """Render a frame if simulated time ``t`` [s] reached the next frame time."""
        if t + 1e-9 < self._next_t:
            return
        self._next_t += 1.0 / self.fps
        self._renderer.update_scene(data, self._camera)
        self._frames.append(self._renderer.render().copy())

    def close(self) -> Path:
        """Encode the frames; returns the path actually written."""
        self._renderer.close()
        if not self._frames:
            raise RuntimeError("no frame was captured")
        ffmpeg = _ffmpeg()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.suffix.lower() != ".gif" and ffmpeg:
            h, w, _ = self._frames[0].shape
            cmd = [
                ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                "-s", f"{w}x{h}", "-r", f"{self.fps:g}", "-i", "-", "-c:v", "libx264",
                "-pix_fmt", "yuv420p", str(self.path),
            ]
            subprocess.run(cmd, input=b"".join(f.tobytes() for f in self._frames), check=True)
            return self.path
        from PIL import Image

        out = self.path.with_suffix(".gif")
        out.parent.mkdir(parents=True, exist_ok=True)
        if self.path.suffix.lower() != ".gif":
            _log.warning("ffmpeg not found: writing an animated GIF to %s instead of %s", out, self.path)
        images = [Image.fromarray(f) for f in self._frames]
        images[0].save(out, save_all=True, append_images=images[1:], duration=int(1000 / self.fps), loop=0)
        return out
