"""Recorded runs: the log format, its round trip and the loader's refusals."""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist.cli import main  # noqa: F401  (the package imports cleanly)
from equilibrist.errors import ParameterError
from equilibrist.runlog import MIN_SAMPLES, RunLog, load_log, write_log


def _log(n=400, rate=200.0, **extra):
    t = np.arange(n) / rate
    cols = {
        "t": t,
        "u": np.sin(t),
        "alpha": 1e-3 * np.cos(t),
        "beta": 1e-2 * t,
        "phi_dot": np.zeros(n),
        **extra,
    }
    return RunLog.from_arrays(cols, rate=rate, source="test")


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_round_trip_is_exact(tmp_path, suffix):
    log = _log(true_alpha=np.linspace(0, 1, 400))
    back = load_log(write_log(log, tmp_path / f"run{suffix}"))
    assert back.rate == 200.0 and back.sensors == "angles" and len(back) == 400
    for name, col in log.columns.items():
        assert np.array_equal(back[name], col), name  # repr() keeps every digit


def test_csv_metadata_is_read(tmp_path):
    text = "# format = equilibrist-log 1\n# rate = 100\n# source = bench\nt,u,alpha,beta,phi_dot\n"
    text += "".join(f"{j / 100},0,0,0,0\n" for j in range(MIN_SAMPLES))
    (tmp_path / "r.csv").write_text(text)
    log = load_log(tmp_path / "r.csv")
    assert log.meta == {"rate": 100.0, "source": "bench"}


def _bad(tmp_path, cols, **meta):
    t = cols["t"]
    body = ",".join(cols) + "\n"
    body += "".join(",".join(repr(float(cols[c][j])) for c in cols) + "\n" for j in range(len(t)))
    head = "".join(f"# {k} = {v}\n" for k, v in meta.items())
    (tmp_path / "bad.csv").write_text(head + body)
    with pytest.raises(ParameterError) as info:
        load_log(tmp_path / "bad.csv")
    return str(info.value)


def test_refusals_name_the_column_and_the_sample(tmp_path):
    n = 100
    t = np.arange(n) / 100.0
    ok = {
        "t": t,
        "u": np.zeros(n),
        "alpha": np.zeros(n),
        "beta": np.zeros(n),
        "phi_dot": np.zeros(n),
    }
    nan = dict(ok, alpha=np.where(np.arange(n) == 7, np.nan, 0.0))
    assert "column 'alpha' is not finite at sample 7" in _bad(tmp_path, nan)
    back = dict(ok, t=np.where(np.arange(n) == 10, t[8], t))
    assert "time is not strictly increasing at sample 10" in _bad(tmp_path, back)
    jitter = dict(ok, t=t + np.where(np.arange(n) == 50, 0.003, 0.0))
    assert "sampling is irregular" in _bad(tmp_path, jitter)
    short = {k: v[:10] for k, v in ok.items()}
    assert f"too short, 10 samples; a log needs at least {MIN_SAMPLES}" in _bad(tmp_path, short)
    no_u = {k: v for k, v in ok.items() if k != "u"}
    assert "missing column(s) u" in _bad(tmp_path, no_u)
    no_sensor = {k: v for k, v in ok.items() if k not in ("alpha", "beta")}
    assert "missing column(s) alpha, beta (or x1, z1, x2, z2)" in _bad(tmp_path, no_sensor)
    odd = dict(ok, temperature=np.zeros(n))
    assert "unknown column 'temperature'" in _bad(tmp_path, odd)
    images = {k: v for k, v in ok.items() if k not in ("alpha", "beta")}
    images |= {c: np.zeros(n) for c in ("x1", "z1", "x2", "z2")}
    assert "need the camera geometry" in _bad(tmp_path, images)
    assert "disagrees with the sample interval" in _bad(tmp_path, ok, rate=200)


def test_not_a_log(tmp_path):
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(ParameterError, match=r"must end in \.csv or \.npz"):
        load_log(tmp_path / "x.txt")
    with pytest.raises(ParameterError, match="cannot read log"):
        load_log(tmp_path / "nope.csv")
    (tmp_path / "t.csv").write_text("t,u\n0,zero\n")
    with pytest.raises(ParameterError, match="row 1, column 'u' is not a number: 'zero'"):
        load_log(tmp_path / "t.csv")
