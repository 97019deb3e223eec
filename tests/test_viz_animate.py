"""GIF/MP4 animations: frame times, interpolation, frame count and size on disk."""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist import OutputError, RobotParams
from equilibrist.viz import VizError, frame_times, render_frames, resample, write_animation

from .test_viz_trajectories import artifact_dir, slow_run

pytest.importorskip("matplotlib")
iio = pytest.importorskip("imageio.v3")

P = RobotParams()
SIZE = (320, 240)


def test_frame_times_real_time_and_slowed():
    t = np.linspace(0.0, 2.0, 21)
    np.testing.assert_allclose(frame_times(t, fps=10), np.linspace(0.0, 2.0, 21), atol=1e-15)
    slow = frame_times(t, fps=10, speed=0.25)  # 4x slowed: 80 video frames for 2 s
    assert slow.size == 81 and slow[1] == pytest.approx(0.025)
    assert frame_times(t, fps=10, speed=2.0).size == 11
    assert frame_times(t + 5.0, fps=4)[0] == 5.0
    with pytest.raises(VizError, match="`fps`"):
        frame_times(t, fps=0)
    with pytest.raises(VizError, match="`speed`"):
        frame_times(t, fps=10, speed=-1)


def test_resample_interpolates_every_column():
    t = np.array([0.0, 1.0, 3.0])
    x = np.outer([0.0, 1.0, 5.0], np.arange(1, 7))
    u = np.array([0.0, 2.0, -2.0])
    xq, uq, extra = resample(t, x, u, [0.5, 2.0], extra={"e": [1.0, 3.0, 3.0]})
    np.testing.assert_allclose(xq, np.outer([0.5, 3.0], np.arange(1, 7)))
    np.testing.assert_allclose(uq, [1.0, 0.0])
    np.testing.assert_allclose(extra["e"], [2.0, 3.0])
    with pytest.raises(VizError, match="`times`"):
        resample(t, x, u, [4.0])
    with pytest.raises(VizError, match="`states`"):
        resample(t, x[:, :5], u, [1.0])
    with pytest.raises(VizError, match="`u`"):
        resample(t, x, u[:2], [1.0])
    with pytest.raises(VizError, match="`t`"):
        resample([0.0, 0.0, 1.0], x, u, [0.5])


def test_frames_change_and_show_saturation():
    t, x, u = slow_run()
    i = int(np.argmax(np.abs(u) >= P.u0))  # first saturated sample (about 3.3 s)
    assert abs(u[i]) == P.u0
    frames = list(
        render_frames(P, t[i - 1 : i + 1], x[i - 1 : i + 1], u[i - 1 : i + 1], fps=100, size=SIZE)
    )
    assert len(frames) == 2 and frames[0].shape == (240, 320, 3) and frames[0].dtype == np.uint8
    red = [np.sum((f[..., 0] > 200) & (f[..., 1] < 80) & (f[..., 2] < 80)) for f in frames]
    assert red[1] > red[0] + 50  # the saturated frame's bar is red


def test_gif_frame_count_and_size(tmp_path):
    t, x, u = slow_run()
    sel = t <= 1.0
    out = write_animation(tmp_path / "run.gif", P, t[sel], x[sel], u[sel], fps=10, size=SIZE)
    frames = iio.imread(out, index=None)
    assert frames.shape[:3] == (11, 240, 320)
    assert iio.immeta(out, index=0)["duration"] == pytest.approx(100, abs=10)
    assert [p.name for p in tmp_path.iterdir()] == ["run.gif"]  # no temp file left


def test_mp4_frame_count_size_and_speed(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as iio2

    t, x, u = slow_run()
    sel = t <= 1.0
    out = write_animation(
        tmp_path / "run.mp4", P, t[sel], x[sel], u[sel], fps=10, speed=0.5, size=(321, 241)
    )
    reader = iio2.get_reader(out, format="FFMPEG")
    try:
        assert reader.count_frames() == 21  # 1 s at half speed, 10 fps
        meta = reader.get_meta_data()
        assert meta["size"] == (322, 242)  # odd sides padded to even for H.264
        assert meta["fps"] == pytest.approx(10.0)
    finally:
        reader.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mp4"]


def test_bad_suffix_and_folder(tmp_path):
    t, x, u = slow_run()
    with pytest.raises(VizError, match="`path`"):
        write_animation(tmp_path / "run.avi", P, t[:3], x[:3], u[:3])
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="cannot create output folder"):
        write_animation(tmp_path / "file" / "no" / "run.gif", P, t[:3], x[:3], u[:3])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    diverged = x[:3].copy()
    diverged[2, 1] = np.inf
    with pytest.raises(VizError, match="finite"):
        write_animation(tmp_path / "run.gif", P, t[:3], diverged, u[:3])
    assert [p.name for p in tmp_path.iterdir()] == ["file"]


def test_gif_artifact(tmp_path):
    """A 6 s real-time GIF of the saturating slow design, for a person to watch."""
    t, x, u = slow_run()
    out = write_animation(
        artifact_dir(tmp_path) / "viz_slow_design.gif",
        P,
        t,
        x,
        u,
        fps=10,
        speed=1.0,
        size=SIZE,
        title="slow design, alpha0 = 0.003",
    )
    assert iio.imread(out, index=None).shape[0] == 61
