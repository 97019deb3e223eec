"""Time-history plots: written as PNG, one panel per signal, +-u0 lines on u."""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.model.dynamics import total_energy
from equilibrist.viz import VizError, trajectory_figure, trajectory_png, write_trajectory_plot

from .test_viz_trajectories import artifact_dir, slow_run

pytest.importorskip("matplotlib")

P = RobotParams()
PNG = b"\x89PNG\r\n\x1a\n"


def test_figure_panels_data_and_limits():
    t, x, u = slow_run()
    fig = trajectory_figure(P, t, x, u, extra={"energy, J": total_energy(P, x)})
    axes = fig.axes
    assert len(axes) == 5
    np.testing.assert_allclose(axes[0].lines[0].get_ydata(), np.degrees(x[:, 0]))
    np.testing.assert_allclose(axes[1].lines[0].get_ydata(), np.degrees(x[:, 1]))
    np.testing.assert_allclose(axes[2].lines[0].get_ydata(), x[:, 5])
    np.testing.assert_allclose(axes[3].lines[0].get_ydata(), u)
    limits = sorted(float(line.get_ydata()[0]) for line in axes[3].lines[1:])
    assert limits == [-P.u0, P.u0]
    assert axes[4].get_ylabel() == "energy, J"
    rad = trajectory_figure(P, t, x, u, angle_unit="rad")
    np.testing.assert_allclose(rad.axes[0].lines[0].get_ydata(), x[:, 0])


def test_png_written_atomically(tmp_path):
    t, x, u = slow_run()
    out = write_trajectory_plot(tmp_path / "run.png", P, t, x, u, title="slow design")
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 10_000
    assert [p.name for p in tmp_path.iterdir()] == ["run.png"]
    import imageio.v3 as iio

    h, w = iio.imread(out).shape[:2]
    assert w == 880 and h == 858  # 8 in wide, four 1.8 in panels, at 110 dpi


def test_bad_inputs():
    t, x, u = slow_run()
    with pytest.raises(VizError, match="`angle_unit`"):
        trajectory_png(P, t, x, u, angle_unit="grad")
    with pytest.raises(VizError, match="extra column `e`"):
        trajectory_png(P, t, x, u, extra={"e": np.zeros(3)})
    with pytest.raises(VizError, match="`path`"):
        write_trajectory_plot("run.jpg", P, t, x, u)


def test_plot_artifact(tmp_path):
    t, x, u = slow_run(0.003, 10.0, 1001)
    out = write_trajectory_plot(
        artifact_dir(tmp_path) / "viz_slow_design.png",
        P,
        t,
        x,
        u,
        extra={"energy, J": total_energy(P, x)},
        title="slow design (4.5), alpha0 = 0.003 rad",
    )
    assert out.read_bytes().startswith(PNG)


def test_the_robustness_plot_uses_the_shares_of_its_legend_and_tables():
    # issue 22 item 23: the plot was in percent while its legend ("level 0.99") and the
    # tables give shares
    from equilibrist.viz.robust_plot import sweep_figure

    pts = [
        {"p": p, "success_recoverable": s, "ci_recoverable": [s - 0.01, min(s + 0.01, 1.0)]}
        for p, s in ((0.05, 1.0), (0.2, 0.9231))
    ]
    data = {
        "rows": [{"controller": "robust", "sweep": pts}],
        "level": 0.99,
        "monte_carlo": {"initial": [0.02, 0, 0, 0, 0, 0], "box": None, "duration": 40.0},
    }
    fig = sweep_figure(data)
    (ax,) = fig.axes
    curve, level = ax.get_lines()
    assert list(curve.get_ydata()) == [1.0, 0.9231] and list(curve.get_xdata()) == [5.0, 20.0]
    assert level.get_label() == "level 0.99" and list(level.get_ydata()) == [0.99, 0.99]
    assert ax.get_ylim()[1] < 1.1 and "share" in ax.get_ylabel()
    assert ax.get_title() == "success against tolerance (from rest at alpha0 = 0.02 rad, 40 s)"
