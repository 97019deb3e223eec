"""The sympy derivation (model/symbolic.py) against the paper's (1.2)-(1.6) and dynamics.py.

The paper's formulas are transcribed here, independently of the module, from
Golubev 2002, sect. 1; every symbolic comparison must simplify to exactly zero.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

sp = pytest.importorskip("sympy")

from equilibrist.errors import ParameterError  # noqa: E402
from equilibrist.model import dynamics  # noqa: E402
from equilibrist.model import symbolic as sym  # noqa: E402
from equilibrist.params import RobotParams  # noqa: E402


def _is_zero(expr) -> bool:
    """Identically zero: expand first (cheap), fall back to a full simplify."""
    e = sp.expand(expr)
    if e == 0:
        return True
    return sp.simplify(sp.trigsimp(e)) == 0


@pytest.fixture(scope="module")
def model() -> sym.LagrangeModel:
    return sym.derive_lagrange()


@pytest.fixture(scope="module")
def paper(model):
    """The printed (1.2)-(1.6) in the model's symbols."""
    p = model.params
    l, a, J_u, J_m, R, M, J, m0, J0, gamma, m, g = (p[n] for n in sym.PARAM_SYMBOLS)
    alpha, beta, _ = model.q
    ad, bd, pd = model.qd
    add, bdd, pdd = model.qdd
    Q = model.Q
    sa, ca = sp.sin(alpha), sp.cos(alpha)
    # (1.4)
    zc = (a * M + l * m) / (M + m)
    b = R * (M + m) * (R + zc)
    c = (M + m) * R**2
    e = J0 + m0 * R**2
    d = M * a**2 + m * l**2 + J + J_m + J_u + e
    k = R * (M + m) * (2 * R + zc)
    a_aa = 2 * b * (1 + ca) + c * (beta**2 + 2 * beta * sa) + d
    a_bb = 2 * c * (1 + ca) + e
    a_ab = k * (1 + ca) + c * beta * sa + e
    a_pp = J_m + gamma**2 * J_u
    a_ap = J_m + gamma * J_u
    Mm = sp.Matrix([[a_aa, -a_ab, a_ap], [-a_ab, a_bb, 0], [a_ap, 0, a_pp]])
    # (1.3)
    T = sp.Rational(1, 2) * (
        a_aa * ad**2 + a_bb * bd**2 + a_pp * pd**2 - 2 * a_ab * ad * bd + 2 * a_ap * ad * pd
    )
    # (1.5)
    U = -(g / R) * (b * ca + c * (1 + beta * sa))
    # (1.6), each row as printed: (lhs, rhs)
    I = b * sa - c * beta * ca
    rows = [
        (
            a_aa * add - a_ab * bdd,
            -a_ap * pdd + I * (ad**2 + g / R) - 2 * c * (beta + sa) * ad * bd,
        ),
        (-a_ab * add + a_bb * bdd, (c * beta - I) * ad**2 + 2 * c * ad * bd * sa - g * c / R * sa),
        (a_ap * add + a_pp * pdd, Q),
    ]
    # right sides in the arrangement of dynamics.force_vector (a_ap phi'' moved left)
    F = sp.Matrix([rows[0][1] + a_ap * pdd, rows[1][1], rows[2][1]])

    # (1.2): squared velocity of the rod point at height z'
    def v2(zp):
        return (
            (2 * R * (R + zp) * (1 + ca) + R**2 * (beta**2 + 2 * beta * sa) + zp**2) * ad**2
            - 2 * R * ((2 * R + zp) * (1 + ca) + R * beta * sa) * ad * bd
            + 2 * R**2 * (1 + ca) * bd**2
        )

    return {"M": Mm, "T": T, "U": U, "rows": rows, "F": F, "v2": v2}


# ---------------------------------------------------------------- (a) mass matrix


@pytest.mark.parametrize("i,j", [(i, j) for i in range(3) for j in range(3)])
def test_mass_matrix_equals_paper_1_3_1_4(model, paper, i, j):
    assert _is_zero(model.mass_matrix[i, j] - paper["M"][i, j])


def test_mass_matrix_is_hessian_of_T(model):
    # the arrangement M q'' = F must be the kinetic-energy matrix, nothing else
    H = sp.hessian(model.T, model.qd)
    assert all(_is_zero(x) for x in (H - model.mass_matrix))


# ---------------------------------------------------------------- (b) equations (1.6)


@pytest.mark.parametrize("row", range(3))
def test_force_vector_equals_paper_1_6(model, paper, row):
    assert _is_zero(model.force_vector[row] - paper["F"][row])


@pytest.mark.parametrize("row", range(3))
def test_lagrange_equations_equal_paper_1_6(model, paper, row):
    # the full residual d/dt dL/dq' - dL/dq - Q_q against lhs - rhs of (1.6) as printed
    lhs, rhs = paper["rows"][row]
    assert _is_zero(model.equations[row] - (lhs - rhs))


def test_generalized_force_works_on_phi_only(model):
    assert model.generalized_forces == (0, 0, model.Q)


# ---------------------------------------------------------------- (c) kinetic energy


def test_rod_point_velocity_equals_paper_1_2(model, paper):
    zp = sp.Symbol("z_prime", real=True)
    v = sym.time_derivative(sym.rod_point(model, zp), model.q, model.qd)
    assert _is_zero((v.T * v)[0, 0] - paper["v2"](zp))


def test_rod_point_reproduces_B_and_C_of_1_1(model):
    p = model.params
    assert sym.rod_point(model, p["l"]) == model.points["B"]
    assert sym.rod_point(model, p["a"]) == model.points["C"]


def test_body_energies_use_1_2(model, paper):
    p = model.params
    ad, _, pd = model.qd
    half = sp.Rational(1, 2)
    board = half * p["M"] * paper["v2"](p["a"]) + half * p["J"] * ad**2
    flywheel = half * p["m"] * paper["v2"](p["l"]) + half * p["J_m"] * (ad + pd) ** 2
    assert _is_zero(model.T_parts["board"] - board)
    assert _is_zero(model.T_parts["flywheel"] - flywheel)


def test_kinetic_energy_equals_paper_1_3(model, paper):
    assert _is_zero(model.T - paper["T"])


# ---------------------------------------------------------------- (d) potential energy


def test_potential_energy_is_minus_U_1_5_up_to_constant(model, paper):
    s = sp.expand(model.V + paper["U"])
    assert all(_is_zero(sp.diff(s, qi)) for qi in model.q)
    # the constant is the cylinder's own weight at height R, dropped from (1.5)
    p = model.params
    assert _is_zero(s - p["m0"] * p["g"] * p["R"])


# ---------------------------------------------------------------- (e) no slip


def test_no_slip_conditions_hold(model):
    assert sym.verify_no_slip(model) == dict.fromkeys(sym.no_slip_residuals(model), True)


def test_no_slip_check_detects_wrong_cylinder_rotation(model):
    # negative control: with the cylinder turning the wrong way the check must fail
    angles = dict(model.angles)
    angles["cylinder"] = -angles["cylinder"]
    bad = dataclasses.replace(model, angles=angles)
    ok = sym.verify_no_slip(bad)
    assert not ok["board_contact_x"] and not ok["floor_contact_x"]


# ---------------------------------------------------------------- (f) numeric agreement


def _random_params(rng: np.random.Generator) -> RobotParams:
    while True:
        R = rng.uniform(0.02, 0.3)
        m0 = rng.uniform(0.5, 10.0)
        try:
            return RobotParams(
                l=rng.uniform(0.3, 2.0),
                a=rng.uniform(0.1, 1.5),
                J_u=10 ** rng.uniform(-5, -3),
                J_m=rng.uniform(0.005, 0.1),
                R=R,
                M=rng.uniform(0.5, 10.0),
                J=rng.uniform(0.05, 1.0),
                m0=m0,
                J0=m0 * R**2 * rng.uniform(0.2, 1.0),
                gamma=rng.uniform(-20.0, 20.0),
                m=rng.uniform(0.5, 5.0),
                g=rng.uniform(1.0, 20.0),
            )
        except ParameterError:  # gamma too near gamma*: draw again
            continue


_PARAM_SETS = [RobotParams(), *(_random_params(np.random.default_rng(s)) for s in range(4))]


@pytest.mark.parametrize("params", _PARAM_SETS, ids=[f"p{i}" for i in range(len(_PARAM_SETS))])
def test_lambdified_model_matches_dynamics(model, params):
    rng = np.random.default_rng(12345)
    n = 50
    x = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-3.0, 3.0, n),
            rng.uniform(-10.0, 10.0, n),
            rng.uniform(-5.0, 5.0, (n, 3)),
        ]
    )
    Q = rng.uniform(-5.0, 5.0, n)
    num = sym.numeric_model(params)
    M_sym, M_ref = num.mass_matrix(x), dynamics.mass_matrix(params, x)
    F_sym, F_ref = num.force_vector(x, Q), dynamics.force_vector(params, x, Q)
    assert M_sym.shape == (n, 3, 3) and F_sym.shape == (n, 3)
    # purely relative: exact zeros must come out exactly zero (observed error ~1e-14)
    np.testing.assert_allclose(M_sym, M_ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose(F_sym, F_ref, rtol=1e-12, atol=0)
    # a single (unbatched) state gives the same numbers
    np.testing.assert_allclose(num.mass_matrix(x[0]), M_sym[0], rtol=1e-15, atol=0)
    np.testing.assert_allclose(num.force_vector(x[0], Q[0]), F_sym[0], rtol=1e-15, atol=0)


def test_numeric_model_rejects_bad_state():
    with pytest.raises(ValueError, match="last axis of length 6"):
        sym.numeric_model(RobotParams()).mass_matrix(np.zeros(5))


def test_missing_sympy_gives_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "sympy", None)
    with pytest.raises(ImportError, match=r"pip install equilibrist\[test\]"):
        sym._sympy()
