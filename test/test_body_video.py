"""The video of a body walk (lipm_mpc_ros.body.video): MuJoCo's offscreen renderer, headless (EGL from Mesa), a
camera following the robot, H.264 through imageio-ffmpeg. A short G1 walk's video has the frames it should, at
the control period's frame rate, each showing the robot (its silhouette against the same camera's floor) in the
middle of the picture; the physics is the same walk as without a video; an unusable backend is one line."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("mink")
imageio = pytest.importorskip("imageio.v2")
pytest.importorskip("imageio_ffmpeg")

from lipm_mpc_ros.body.preset import load_preset  # noqa: E402
from lipm_mpc_ros.body.model import Body  # noqa: E402
from lipm_mpc_ros.body.video import VideoError, VideoRecorder, VideoSettings, gl_context  # noqa: E402
from lipm_mpc_ros.body.walk import walk_body  # noqa: E402
from lipm_mpc_ros.footsteps import walking_plan  # noqa: E402

PLAN = walking_plan(steps=2, step_length=0.15, step_width=0.2)
DURATION = 1.5  # s: the weight shift and the first step's lift-off


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 1.5 s G1 walk recorded; the raw pictures of frames 1 and 20, each with the floor alone from that camera."""
    preset = load_preset("g1")
    settings = preset.controller_settings(values={"solver_time_budget": 10.0})
    path = tmp_path_factory.mktemp("video") / "g1.mp4"
    body = Body(preset, visual=True)
    recorder = VideoRecorder(path, body, settings.control_period, VideoSettings())
    raw: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def tick(loop):
        recorder(loop)
        if recorder.frames in (1, 20) and recorder.frames not in raw:
            raw[recorder.frames] = (recorder.renderer.render(), recorder.renderer.render(robot=False))

    try:
        result = walk_body(PLAN, preset, settings, body=body, on_tick=tick, duration=DURATION)
    finally:
        recorder.close()
    return preset, settings, path, result, recorder, raw


def test_a_short_walk_video_has_one_frame_every_three_ticks_in_real_time(recorded):
    _, settings, path, result, recorder, _ = recorded
    ticks = len(result.time)
    assert recorder.stride == 3 and recorder.fps == pytest.approx(1.0 / (3 * settings.control_period))
    assert recorder.frames == -(-ticks // 3)  # ticks 0, 3, 6, ...
    reader = imageio.get_reader(str(path), format="FFMPEG")
    assert reader.get_meta_data()["fps"] == pytest.approx(recorder.fps, rel=0.01)
    frames = [frame for frame in reader]
    reader.close()
    assert len(frames) == recorder.frames
    assert all(frame.shape == (240, 320, 3) for frame in frames)
    assert min(float(frame.std()) for frame in frames) > 20.0  # not blank
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 1.0  # the robot moved


def test_every_sampled_frame_shows_the_robot_in_the_middle(recorded):
    path, raw = recorded[2], recorded[5]
    reader = imageio.get_reader(str(path), format="FFMPEG")
    frames = [frame for frame in reader]
    reader.close()
    assert sorted(raw) == [1, 20]
    for number, (picture, floor) in raw.items():
        decoded = frames[number - 1].astype(int)
        assert np.abs(decoded - picture).mean() < 6.0  # the file holds the rendered picture (lossy, close)
        silhouette = np.abs(picture.astype(int) - floor).sum(axis=2) > 30
        share = silhouette.mean()
        assert 0.03 < share < 0.6, share  # the robot covers a good part of the frame, not all of it
        rows, columns = np.nonzero(silhouette)
        assert abs(columns.mean() / picture.shape[1] - 0.5) < 0.15  # the camera follows: in the middle
        assert rows.max() - rows.min() > 0.5 * picture.shape[0]  # standing: taller than half the frame


def test_the_video_walk_is_the_walk_without_a_video(recorded):
    preset, settings, _, result, _, _ = recorded
    plain = walk_body(PLAN, preset, settings, duration=DURATION)
    assert np.array_equal(plain.com, result.com) and np.array_equal(plain.cop, result.cop, equal_nan=True)


def test_an_unusable_backend_is_one_line_naming_it(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "nonsense")
    with pytest.raises(VideoError, match="MUJOCO_GL='nonsense'") as error:
        gl_context(320, 240)
    assert "\n" not in str(error.value) and "libegl" in str(error.value)
