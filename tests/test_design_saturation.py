"""The saturation-aware design: modal identities (S1)-(S4) and the measured region."""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.analysis.null_controllable import largest_along, unstable_voltage_mode
from equilibrist.design.saturation import (
    SATURATION_AWARE_DAMPING,
    SATURATION_AWARE_UNSTABLE_POLE,
    modal_basis,
    saturation_aware,
    saturation_aware_gains,
)
from equilibrist.errors import DesignError
from equilibrist.model.linear import voltage_state_space
from equilibrist.region import RunConfig, largest_recoverable
from equilibrist.region.tuning import optimize_saturation_aware

P = RobotParams()
A, B = voltage_state_space(P)
#: The two eigenvalues the design must leave alone (S2).
UNTOUCHED = (-19.34655616, -3.37324022)


def test_modal_basis_identities():
    m = modal_basis(P)
    # W A = L W (the three modes span an invariant subspace of A^T) and w . B = 1 (S1)
    np.testing.assert_allclose(m.W @ A, m.L @ m.W, atol=1e-10 * np.abs(A).max())
    assert m.b[0] == pytest.approx(1.0, rel=1e-12)
    assert m.lam == pytest.approx(3.3799403, abs=1e-6)
    assert m.mu.real == pytest.approx(-0.00128751, abs=1e-7)
    assert m.mu.imag == pytest.approx(2.69274049, abs=1e-7)


def test_default_design_places_three_poles_and_leaves_two():
    d = saturation_aware(P)
    want = [
        SATURATION_AWARE_UNSTABLE_POLE,
        complex(-SATURATION_AWARE_DAMPING, 2.69274049),
        complex(-SATURATION_AWARE_DAMPING, -2.69274049),
        *UNTOUCHED,
    ]
    np.testing.assert_allclose(np.sort_complex(d.poles), np.sort_complex(want), atol=1e-6)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(A + B @ d.gains[None])), np.sort_complex(d.poles)
    )
    # k = -kappa w + k_s (S4) with kappa > lam: the slab condition (S3)
    _, w = unstable_voltage_mode(P)
    np.testing.assert_allclose(d.gains, -d.kappa * w + d.stable_part, rtol=1e-10, atol=1e-9)
    assert d.slab_condition and d.kappa == pytest.approx(9.0268, rel=1e-4)
    np.testing.assert_array_equal(saturation_aware_gains(P), d.gains)


def test_undamped_case_is_pure_unstable_mode_feedback():
    # with sigma = the open-loop decay the swing needs no gain: k = -(lam - p_u) w exactly
    m = modal_basis(P)
    d = saturation_aware(P, unstable_pole=-5.0, damping=-m.mu.real)
    np.testing.assert_allclose(d.gains, -(m.lam + 5.0) * m.w, rtol=1e-8)
    assert np.abs(d.stable_part).max() <= 1e-8 * np.abs(d.gains).max()


def test_saturated_unstable_mode_law_recovers_the_whole_slab():
    # (S3) on the linear plant: u = -u0 sat(kappa z / u0) from z0 = 0.995 u0 / lam;
    # z must fall monotonically (RK4, dt = 1 ms; the only slow phase is near the edge)
    lam, w = unstable_voltage_mode(P)
    kappa = 2.0 * lam
    x = np.array([0.995 * largest_along(P, (1, 0, 0, 0, 0)), 0, 0, 0, 0])
    f = lambda x: A @ x + B[:, 0] * np.clip(-kappa * (w @ x), -P.u0, P.u0)  # noqa: E731
    z = [w @ x]
    dt = 1e-3
    for _ in range(6000):
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        z.append(w @ x)
    z = np.array(z)
    assert z[0] == pytest.approx(0.995 * P.u0 / lam, rel=1e-12)
    assert np.all(np.diff(z) < 0) and abs(z[-1]) < 1e-6 * z[0]


def test_measured_region_reaches_the_null_controllable_limit():
    # nonlinear model (1.6)+(4.1), saturated law (4.5), 1 kHz, 60 s: the brief's goal is
    # >= 0.9 of the linear limit 0.03244 rad (>= 0.0292) and >= 5x paper-slow (0.00279);
    # measured 0.03239 (bisection bracket 1e-3 of its upper end, 3e-5 rad)
    cfg = RunConfig(params=P, gains=tuple(saturation_aware_gains(P)), duration=60.0)
    dirs = np.zeros((2, 6))
    dirs[0, 0] = dirs[1, 1] = 1.0
    res = largest_recoverable(
        cfg, dirs, s_max=[0.04, 0.5], n_scan=16, tolerance=1e-3, progress=False
    )
    alpha, beta = res.largest
    lim_a, lim_b = largest_along(P, (1, 0, 0, 0, 0)), largest_along(P, (0, 1, 0, 0, 0))
    assert alpha >= 0.99 * lim_a and alpha <= lim_a + 4e-5
    hi_a, hi_b = res.first_failure
    assert hi_a - alpha <= 1e-3 * hi_a and hi_b - beta <= 1e-3 * hi_b
    assert alpha >= 5 * 0.00279
    assert beta >= 0.99 * lim_b and beta <= lim_b + 5e-4
    assert res.failure == ["floor", "floor"]  # just outside the slab it falls


def test_optimizer_rejects_the_underdamped_design():
    # sigma = 0.1 does not settle within a 20 s horizon: the search must pick sigma = 1
    res = optimize_saturation_aware(
        P, unstable_poles=(-3.0,), dampings=(0.1, 1.0), duration=20.0, n_scan=8
    )
    assert res.best.damping == 1.0
    by = {r["damping"]: r for r in res.rows}
    assert by[1.0]["alpha"] > 0.99 * res.limits[0] > 3 * by[0.1]["alpha"]
    assert np.isfinite(by[1.0]["settling_time"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"unstable_pole": 1.0}, "`unstable_pole` must be finite and < 0"),
        ({"damping": 0.0}, "`damping` must be finite and > 0"),
        ({"frequency": -1.0}, "`frequency` must be > 0"),
    ],
)
def test_bad_design_requests(kwargs, match):
    with pytest.raises(DesignError, match=match):
        saturation_aware(P, **kwargs)


def test_design_layer_imports_no_simulation():
    # layering: design -> simulation -> region; the simulation-based search is in
    # region.tuning, and design/saturation.py imports nothing above the design layer
    import ast
    from pathlib import Path

    import equilibrist.design.saturation as mod

    tree = ast.parse(Path(mod.__file__).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            imported.add("." * node.level + (node.module or ""))
        elif isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
    higher = ("sim", "region", "viz", "cli", "compare")
    bad = [m for m in imported if any(m.lstrip(".").split(".")[0] == h for h in higher)]
    bad += [m for m in imported if m.startswith("equilibrist.") and m.split(".")[1] in higher]
    assert bad == []
    assert not hasattr(mod, "optimize_saturation_aware")
