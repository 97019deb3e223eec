"""What each choice of the identification run's design is worth, by the Fisher proxy.

For the prior of trial 0 of ``bench_identify.py`` (a robot within +-20 % of section 7,
J, J_m, J_u, J0, c1, c2 unknown within +-20 %), ``design_experiment`` (10 drawn robots,
60 s at 200 Hz, the benchmark's sensor noise, 300 more robots on the linear loop) under
each variant; printed: the peaks that the limits bound (the largest of the nonlinear runs
and the linear loops), the largest |beta|, and the expected relative standard errors
of J_u, c1 and J from the fit's Fisher information on the noise-free run - on the
prior and the worst over the drawn robots.  No trial is identified: this is the fast
proxy the design itself uses (its errors match the fit's, docs/identification.md).

Run::

    PYTHONPATH=src python benchmarks/design_identify.py     # ~2 min
"""

from __future__ import annotations

import importlib
import time

import numpy as np
from bench_identify import CAMERA, SETTINGS, UNKNOWN, robots

import equilibrist.ident.experiment as experiment
import equilibrist.ident.input_design as input_design
from equilibrist.sim import CameraMeasurement
from equilibrist.tolerance import uniform_tolerances

# the module (the package's `identify` is the function of the same name)
identify_module = importlib.import_module("equilibrist.ident.identify")


def _schroeder_only(freqs, amplitudes, gains, times, **_):
    ph = input_design.schroeder_phases(np.asarray(amplitudes) ** 2)
    return ph, 0.0, 0.0


VARIANTS = [
    ("flat multisine 0.05-1 Hz, no fade-in (before)", {"kind": "multisine", "ramp": 0.0}, {}),
    ("flat multisine 0.05-1 Hz, 5 s fade-in", {"kind": "multisine"}, {}),
    ("flat multisine 0.05-2 Hz", {"kind": "multisine", "band": (0.05, 2.0)}, {}),
    ("optimal (default)", {}, {}),
    ("optimal, no fade-in", {"ramp": 0.0}, {}),
    ("optimal, Schroeder phases", {}, {"phases": True}),
    ("optimal, flat share 0", {}, {"flat_share": 0.0}),
    ("optimal, flat share 0.4", {}, {"flat_share": 0.4}),
    ("optimal, band 0.05-1 Hz", {"band": (0.05, 1.0)}, {}),
    ("optimal, band 0.05-5 Hz", {"band": (0.05, 5.0)}, {}),
    ("optimal, nc limit 0.7", {"nc_limit": 0.7}, {}),
    ("optimal, u limit 1.0 u0", {"u_limit": 1.0}, {}),
    ("optimal, no tilt limit", {"alpha_limit": 1.5}, {}),
    ("optimal, 4 s segments", {}, {"segment": 4.0}),
]


def main() -> None:
    truth, prior = robots(0)
    sa, sb = CameraMeasurement(truth, CAMERA, noise_std=SETTINGS["camera_noise"]).angle_noise_std()
    print(
        f"{'variant':48s} {'nc':>5} {'|u|,V':>6} {'|a|':>6} {'|b|':>5} "
        f"{'J_u':>6} {'c1':>6} {'J':>6} | worst {'J_u':>6} {'c1':>6} {'J':>6} {'s':>5}"
    )
    for name, options, patches in VARIANTS:
        saved = (
            input_design.FLAT_SHARE,
            experiment.low_crest_phases,
            identify_module.DEFAULT_SEGMENT,
        )
        if "flat_share" in patches:
            input_design.FLAT_SHARE = patches["flat_share"]
        if patches.get("phases"):
            experiment.low_crest_phases = _schroeder_only
        if "segment" in patches:
            identify_module.DEFAULT_SEGMENT = patches["segment"]
        t0 = time.perf_counter()
        try:
            s = experiment.design_experiment(
                prior,
                uniform_tolerances(SETTINGS["spread"], UNKNOWN),
                sensor_std=(sa, sb, SETTINGS["encoder_noise"]),
                robots=SETTINGS["design_robots"],
                seed=0,
                **options,
            )
        finally:
            (
                input_design.FLAT_SHARE,
                experiment.low_crest_phases,
                identify_module.DEFAULT_SEGMENT,
            ) = saved
        c = s.check
        e, w = c["expected_relative_std_error"], c["worst_expected_relative_std_error"]
        nc = max(c["peak_null_controllable_value"], c["linear_peak_null_controllable_value"])
        u = max(c["peak_voltage"], c["linear_peak_voltage"])
        alpha = max(c["peak_alpha"], c["linear_peak_alpha"])
        print(
            f"{name:48s} {nc:5.3f} {u:6.2f} "
            f"{alpha:6.4f} {c['peak_beta']:5.2f} {e['J_u']:6.2%} {e['c1']:6.2%} "
            f"{e['J']:6.2%} |       {w['J_u']:6.2%} {w['c1']:6.2%} {w['J']:6.2%} "
            f"{time.perf_counter() - t0:5.1f}"
        )


if __name__ == "__main__":
    main()
