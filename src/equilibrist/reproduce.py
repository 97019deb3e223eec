"""Every number printed in section 7, side by side with ours.

A computed value *matches* when it agrees with the printed digits: the paper rounds
some values and truncates others (chi = 0.83486 is printed 0.834, k1 = -81677 as
-0.816e5), so a value matches if rounding or truncating it to the printed number of
digits gives the printed number, i.e. ``-ulp/2 <= |computed| - |paper| < ulp`` with ulp
one unit of the last printed digit (and the same sign).  Anything else is an
*erratum*, explained in ``docs/errata.md``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from decimal import Decimal

import numpy as np

from .analysis.stabilizability import (
    alpha_range,
    mu_roots,
    region_coefficients,
    region_coefficients_paper,
)
from .design.paper import (
    PAPER_FAST_BASE_POLES,
    PAPER_SLOW_POLES,
    k4_zero_design,
    paper_gains,
)
from .params import RobotParams

__all__ = [
    "STATUSES",
    "ReproRow",
    "consistent_with_print",
    "format_table",
    "is_section7",
    "reproduce",
    "summary_line",
]

#: Section 7 values exactly as printed (strings keep the printed precision).
PAPER_VALUES: dict[str, str] = {
    "mu1": "-7.3",
    "mu2": "11.5",
    "a_alpha": "-3.6",
    "a_beta": "-4.45",
    "alpha_range": "3",
    "chi": "0.834",
    "k1_fast": "-0.816e5",
    "k2_fast": "0.101e5",
    "k3_fast": "-0.139e5",
    "k4_fast": "0",
    "k5_fast": "-0.337e3",
    "k1_slow": "-0.64e2",
    "k2_slow": "0.449e1",
    "k3_slow": "-0.144e2",
    "k4_slow": "0.53",
    "k5_slow": "-0.95",
}


#: Statuses of a row: the printed value agrees or is an erratum (section 7 robot only),
#: or the value is computed for another robot, for which the paper prints nothing.
STATUSES: tuple[str, ...] = ("match", "erratum", "computed")


@dataclass(frozen=True)
class ReproRow:
    """One line of the reproduction table."""

    name: str
    paper: float | None
    """The value printed in section 7 (None for a robot other than the section 7 one)."""
    computed: float
    """The value for the robot (NaN where it does not exist, e.g. chi when (4.6) fails)."""
    status: str
    """``"match"`` or ``"erratum"`` (section 7 robot), ``"computed"`` (another robot)."""
    note: str

    @property
    def rel_diff(self) -> float | None:
        """(computed - paper) / |paper|; None without a printed value or for a printed 0."""
        if self.paper is None or self.paper == 0.0:
            return None
        return (self.computed - self.paper) / abs(self.paper)

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def consistent_with_print(computed: float, printed: str, *, zero_atol: float = 0.0) -> bool:
    """True if rounding or truncating ``computed`` to the printed digits gives ``printed``.

    ``zero_atol`` is the tolerance for a printed exact zero (a quantity zero by design).
    """
    dec = Decimal(printed)
    paper = float(dec)
    if paper == 0.0:
        return abs(computed) <= zero_atol
    if np.sign(computed) != np.sign(paper):
        return False
    ulp = float(Decimal(1).scaleb(dec.as_tuple().exponent))
    diff = abs(computed) - abs(paper)
    slack = 1e-12 * abs(paper)
    return -0.5 * ulp - slack <= diff < ulp + slack


def _how_printed(computed: float, printed: str) -> str:
    """'rounds' or 'truncates' - how the computed value becomes the printed digits."""
    dec = Decimal(printed)
    ulp = float(Decimal(1).scaleb(dec.as_tuple().exponent))
    return "rounds" if abs(abs(computed) - abs(float(dec))) <= 0.5 * ulp else "truncates"


def is_section7(params: RobotParams) -> bool:
    """Whether ``params`` is the section 7 robot the paper's printed numbers are for."""
    return params == RobotParams()


def _computed(params: RobotParams) -> tuple[dict[str, float], dict[str, float], dict[str, str]]:
    """Values, auxiliary values, and why a value does not exist (by name)."""
    from .design.paper import criterion_46, z_c_bar
    from .errors import DesignError

    mu1, mu2 = mu_roots(params)
    a_alpha, a_beta = region_coefficients(params)
    pa_alpha, pa_beta = region_coefficients_paper(params)
    values = {
        "mu1": mu1,
        "mu2": mu2,
        "a_alpha": a_alpha,
        "a_beta": a_beta,
        "alpha_range": alpha_range(params),
    }
    missing: dict[str, str] = {}
    scale = 1.0
    if criterion_46(params):
        try:
            fast = k4_zero_design(params, PAPER_FAST_BASE_POLES)
            values["chi"] = fast.chi
            for i in range(5):
                values[f"k{i + 1}_fast"] = float(fast.gains[i])
            scale = float(np.max(np.abs(fast.gains)))
        except DesignError as err:
            missing.update(dict.fromkeys(["chi", *(f"k{i}_fast" for i in range(1, 6))], str(err)))
    else:
        why = (
            f"no k4 = 0 design: criterion (4.6) fails, z'_c = {params.z_c:.4g} m <= "
            f"z-bar'_c = {z_c_bar(params):.4g} m (the robot is too short to do without "
            "measuring beta')"
        )
        missing.update(dict.fromkeys(["chi", *(f"k{i}_fast" for i in range(1, 6))], why))
    try:
        slow = paper_gains(params, PAPER_SLOW_POLES)
        for i in range(5):
            values[f"k{i + 1}_slow"] = float(slow[i])
    except DesignError as err:
        missing.update({f"k{i}_slow": str(err) for i in range(1, 6)})
    for name in missing:
        values[name] = float("nan")
    extra = {
        "a_alpha_formula": pa_alpha,
        "a_beta_formula": pa_beta,
        "alpha_range_formula": alpha_range(params, paper_formula=True),
        "k_fast_scale": scale,
    }
    return values, extra, missing


def _formula_notes(values: dict[str, float], extra: dict[str, float]) -> dict[str, str]:
    """Where the paper's *formula* can be evaluated for any robot, beside the exact value."""
    return {
        "a_alpha": (
            f"(5.18) as printed gives {extra['a_alpha_formula']:.4g} V, the exact region "
            f"{values['a_alpha']:.4g} V (errata E1, E2 explain the difference)"
        ),
        "a_beta": (
            f"(5.18) as printed gives {extra['a_beta_formula']:.4g} V, the exact region "
            f"{values['a_beta']:.4g} V (errata E2)"
        ),
        "alpha_range": (
            f"|alpha| < u0/|a_alpha| = {values['alpha_range']:.4g} rad "
            f"({extra['alpha_range_formula']:.4g} by the printed formula)"
        ),
    }


def _notes(values: dict[str, float], extra: dict[str, float], params: RobotParams) -> dict:
    a_bb = params.a_betabeta
    return {
        "a_alpha": (
            f"(5.18) as printed gives {extra['a_alpha_formula']:.4g} V, the exact region "
            f"{values['a_alpha']:.4g} V; the printed -3.6 equals the formula times "
            f"a_bb = {a_bb:.4g} ({extra['a_alpha_formula'] * a_bb:.3g}): a lost factor "
            "(errata E1, E2)"
        ),
        "a_beta": (
            f"-4.45 follows (5.18) as printed ({extra['a_beta_formula']:.4g}), but (5.8) "
            f"misstates the modal input: the exact coefficient is {values['a_beta']:.4g} V "
            "(errata E2)"
        ),
        "alpha_range": (
            f"with beta = alpha' = beta' = 0 the region is |alpha| < u0/|a_alpha| = "
            f"{values['alpha_range']:.4g} rad ({extra['alpha_range_formula']:.4g} by the "
            "printed formula), not -3..3 rad; it does not exceed -pi/2..pi/2 (errata E1)"
        ),
        "k2_slow": (
            f"computed {values['k2_slow']:.5g}; neither rounding nor truncation gives "
            "4.49 (g = 9.8 gives 4.4962); a 0.2 % misprint or a different g (errata E3)"
        ),
    }


def reproduce(params: RobotParams | None = None) -> list[ReproRow]:
    """The section 7 table: paper value, computed value and status for each quantity.

    Parameters
    ----------
    params
        Robot parameters; the default is the section 7 robot the printed numbers are
        for, and only for it are values compared with the paper ("match" or "erratum").
        For another robot every row is "computed": the values for that robot, with the
        paper's formulas evaluated beside the exact ones where they apply, and never a
        difference from the paper called an erratum.  A quantity that does not exist
        for the robot (the k4 = 0 design when criterion (4.6) fails) is NaN, and its note
        says why.
    """
    params = params or RobotParams()
    values, extra, missing = _computed(params)
    paper_robot = is_section7(params)
    notes = _notes(values, extra, params) if paper_robot else _formula_notes(values, extra)
    rows = []
    for name, printed in PAPER_VALUES.items():
        computed = values[name]
        if not paper_robot:
            rows.append(
                ReproRow(
                    name=name,
                    paper=None,
                    computed=float(computed),
                    status="computed",
                    note=missing.get(name, notes.get(name, "")),
                )
            )
            continue
        zero_atol = 1e-9 * extra["k_fast_scale"]
        ok = consistent_with_print(computed, printed, zero_atol=zero_atol)
        if ok:
            note = f"{_how_printed(computed, printed)} to the printed {printed}"
            if name == "k4_fast":
                note = f"zero by design (4.8); computed residue {computed:.2g}"
        else:
            note = notes.get(name, "disagrees with the printed digits")
        rows.append(
            ReproRow(
                name=name,
                paper=float(Decimal(printed)),
                computed=float(computed),
                status="match" if ok else "erratum",
                note=note,
            )
        )
    return rows


def summary_line(rows: list[ReproRow]) -> str:
    """One line under the table: the counts for section 7, what was done otherwise."""
    if all(r.status == "computed" for r in rows):
        absent = [r.name for r in rows if r.computed != r.computed]
        tail = f"; {', '.join(absent)} do not exist for it (see the notes)" if absent else ""
        return (
            "This robot is not the section 7 robot the paper's numbers are for: its values "
            f"are computed, not compared{tail}."
        )
    n_err = sum(r.status == "erratum" for r in rows)
    return f"{len(rows) - n_err} match, {n_err} erratum (see docs/errata.md)"


def format_table(rows: list[ReproRow]) -> str:
    """Plain-text table of the rows (fixed-width columns, one row per line)."""
    header = ("name", "paper", "computed", "rel.diff", "status", "note")
    lines = []
    body = []
    for r in rows:
        rel = "n/a" if r.rel_diff is None else f"{r.rel_diff:+.2e}"
        paper = "-" if r.paper is None else f"{r.paper:.6g}"
        body.append((r.name, paper, f"{r.computed:.6g}", rel, r.status, r.note))
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(header[:-1])]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths) + "  {}"
    lines.append(fmt.format(*header))
    lines.append(fmt.format(*("-" * w for w in widths), "-" * 4))
    lines.extend(fmt.format(*b) for b in body)
    return "\n".join(lines)
