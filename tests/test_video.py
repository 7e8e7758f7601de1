"""``--video``: an offscreen MP4 of a run (EGL rendering, ffmpeg from imageio-ffmpeg)."""

import os
import subprocess
import sys


def test_throw_video_is_an_mp4(tmp_path) -> None:
    out = tmp_path / "run"
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.run(
        [sys.executable, "-m", "coreach.cli", "run", "throw", "--out", str(out),
         "--video", str(out / "throw.mp4"), "--no-progress"],
        capture_output=True, text=True, env=env, timeout=300,
    )
    assert proc.returncode in (0, 1), proc.stderr  # 1 = ran, interception failed
    video = out / "throw.mp4"
    assert video.is_file(), proc.stderr
    head = video.read_bytes()[:12]
    assert head[4:8] == b"ftyp"  # an MP4 container, not the GIF fallback
    assert video.stat().st_size > 10_000
