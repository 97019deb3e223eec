"""Optimal input design: the per-line information and gains against simulation, the
power optimization and the phases against known answers."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.ident.experiment import ACCELERATION_LADDER, PROCESS_STD, _expected_errors
from equilibrist.ident.input_design import (
    fade_in,
    line_gains,
    line_information,
    linear_peaks,
    low_crest_phases,
    optimal_powers,
    schroeder_phases,
    synthesize,
)
from equilibrist.registry import design_gains
from equilibrist.sim import CAMERA_OUTPUTS, IdealMeasurement, Sampling, simulate_loop
from equilibrist.sim.controllers import ObserverFeedback
from equilibrist.sim.excitation import ExcitedController
from equilibrist.sim.options import Convergence

P = RobotParams()
STD = (2.83e-4, 2.14e-3, 1e-3)
UNKNOWN = ("J", "J_m", "J_u", "J0", "c1", "c2")
RATE = 200.0
#: A robot 10-20 % off the observer's (the design's prior), as the truth would be.
OTHER = replace(P, J=0.85 * P.J, J_u=1.15 * P.J_u, J0=1.1 * P.J0, c1=0.9 * P.c1, c2=1.1 * P.c2)


@pytest.fixture(scope="module")
def observer():
    k = design_gains("lqr", P, rate=RATE)
    return ObserverFeedback(
        P,
        k,
        rate=RATE,
        measurement_std=STD,
        process_std=PROCESS_STD,
        acceleration_std=ACCELERATION_LADDER[0],
    )


def _run(robot, observer, e):
    b = simulate_loop(
        robot,
        np.zeros(6),
        ExcitedController(observer, e, rate=RATE),
        measurement=IdealMeasurement(outputs=CAMERA_OUTPUTS),
        duration=(e.size - 1) / RATE,
        sampling=Sampling(rate=RATE),
        convergence=Convergence(tol=0.0),
        record_samples=True,
    )
    return b.samples.state[0][:, [0, 1, 3, 4, 5]], b.samples.u[0]


def test_line_gains_are_the_simulated_loop_in_steady_state(observer):
    # the nonlinear loop (robot, Kalman observer, law) under one 0.4 Hz line of 1 V on
    # a robot the observer was not built for: the amplitude and phase of u, of the
    # null-controllable value and of alpha after the transient, fitted by least squares
    from equilibrist.analysis.null_controllable import null_controllable_value

    f = 0.4
    n = round(40.0 * RATE) + 1
    t = np.arange(n) / RATE
    x, u = _run(OTHER, observer, np.cos(2 * math.pi * f * t))
    nc = null_controllable_value(OTHER, x)
    late = t >= 20.0
    basis = np.column_stack([np.cos(2 * math.pi * f * t[late]), -np.sin(2 * math.pi * f * t[late])])
    measured = []
    for signal in (u, nc, x[:, 0]):
        coef = np.linalg.lstsq(basis, signal[late], rcond=None)[0]
        measured.append(coef[0] + 1j * coef[1])
    g = line_gains(OTHER, observer, [f])[:, 0]
    # the law cancels most of the line here (|u| ~ 0.1 V per volt): the swing
    assert abs(g[0]) < 0.3
    np.testing.assert_allclose(np.array(measured), g, rtol=2e-3)


def test_line_information_is_the_fits_own_information(observer):
    # independent routes: closed-form steady-state lines with each segment's free
    # response projected out, against the multiple-shooting fit's Fisher information
    # (finite differences of the nonlinear RK4 segments) of the simulated run
    n = round(60.0 * RATE) + 1
    freqs = np.arange(1, 21) / 20.0  # the flat multisine of 0.05-1 Hz
    amps = np.full(freqs.size, 1.0)
    e = synthesize(n, rate=RATE, freqs=freqs, amplitudes=amps, phases=schroeder_phases(amps))
    for robot in (P, OTHER):
        x, u = _run(robot, observer, e)
        sim = _expected_errors(robot, x, u, Sampling(rate=RATE), STD, UNKNOWN)
        g = line_gains(robot, observer, freqs)[0]
        info = line_information(
            robot, freqs, rate=RATE, sensor_std=STD, free=UNKNOWN, segment_samples=401, segments=30
        )
        F = np.einsum("k,kij->ij", np.abs(g * amps) ** 2, info)
        closed = np.sqrt(np.diag(np.linalg.inv(F)))
        # what the closed form leaves out, a few per cent each: the switch-on transient,
        # the sensor offsets the fit estimates, and the cross terms of lines 1/segment
        # (0.5 Hz) apart, which are not orthogonal over a segment
        np.testing.assert_allclose(closed, [sim[n] for n in UNKNOWN], rtol=0.1)
        # J_u, c1, c2 (the weakest unknown and its partners) to 1 %
        np.testing.assert_allclose(
            closed[[2, 4, 5]], [sim[n] for n in ("J_u", "c1", "c2")], rtol=0.01
        )


def test_powers_where_one_line_is_the_best_buy():
    # one unknown, three lines of equal cost: the best design puts the free power on
    # the most informative line, the flat share on all
    info = np.array([1.0, 4.0, 2.0])[None, :, None, None]
    cost = np.ones((1, 1, 3))
    x = optimal_powers(info, cost, flat_share=0.3)
    np.testing.assert_allclose(x, [0.1, 0.8, 0.1], atol=2e-3)
    assert np.sum(x * cost[0, 0]) == pytest.approx(1.0)  # at the limit


def test_powers_that_balance_two_unknowns():
    # each line tells one unknown; the second line costs three times as much: the
    # minimax design gives both variances the same value, x1 = x2 = 1/4 (x1 + 3 x2 = 1);
    # the smooth maximum shifts it by a few per cent
    info = np.zeros((1, 2, 2, 2))
    info[0, 0, 0, 0] = 1.0
    info[0, 1, 1, 1] = 1.0
    cost = np.array([[[1.0, 3.0]]])
    x = optimal_powers(info, cost, flat_share=0.0)
    np.testing.assert_allclose(x, [0.25, 0.25], rtol=0.06)
    assert x[0] + 3 * x[1] == pytest.approx(1.0)


def test_phases_lower_the_peak_but_not_below_the_rms():
    freqs = np.arange(1, 21) / 20.0
    amps = np.linspace(1.0, 2.0, 20)
    t = np.arange(0.0, 20.0, 1.0 / 32.0)
    gains = np.vstack([np.ones(20), 1.0 / (1.0 + 2j * freqs)])
    phases, before, after = low_crest_phases(freqs, amps, gains, t)
    assert after < 0.9 * before
    for g in gains:
        s = synthesize(t.size, rate=32.0, freqs=freqs, amplitudes=np.abs(g) * amps, phases=phases)
        rms = math.sqrt(np.sum((np.abs(g) * amps) ** 2) / 2.0)
        assert rms < np.abs(s).max() <= after * 1.001  # a peak is at least the RMS
    # one line: its peak whatever the phase
    _, b1, a1 = low_crest_phases([0.5], [2.0], np.array([[1.5]]), t)
    assert b1 == pytest.approx(3.0, rel=1e-3) and a1 == pytest.approx(b1)


def test_fade_in_is_a_raised_cosine():
    r = fade_in(2001, rate=200.0, seconds=5.0)
    assert r[0] == 0.0 and r[500] == pytest.approx(0.5) and np.all(r[1000:] == 1.0)
    assert np.all(np.diff(r) >= 0)
    assert np.all(fade_in(10, rate=1.0, seconds=0.0) == 1.0)


def test_linear_peaks_are_the_nonlinear_runs_peaks(observer):
    # the batched linear loop against simulate_loop on two robots, under a faded-in
    # two-line excitation near the swing (where the law cancels most of it)
    from equilibrist.analysis.null_controllable import null_controllable_value

    n = round(30.0 * RATE) + 1
    e = synthesize(n, rate=RATE, freqs=[0.4, 1.5], amplitudes=[8.0, 1.0], phases=[0.0, 1.0])
    e *= fade_in(n, rate=RATE, seconds=5.0)
    peaks = linear_peaks([P, OTHER], observer, e)
    for robot, row in zip((P, OTHER), peaks, strict=True):
        x, u = _run(robot, observer, e)
        nc = np.abs(null_controllable_value(robot, x)).max()
        np.testing.assert_allclose(row, [np.abs(u).max(), nc, np.abs(x[:, 0]).max()], rtol=3e-3)
    assert peaks[0, 2] > 0.01  # the board really rocks
