"""Seeded batches through every path of the compiled core, for the bit-identity test.

Each case returns named arrays (final states, outcomes, event times, records, step
counts).  ``tests/data/kernel_bits.json`` holds their SHA-256 digests as the kernel
computed them before it became a package (commit e0d8fe9, ``sim/_kernel.py``);
``test_kernel_bits.py`` asserts that the package computes the same bits.  Regenerate
only for an intended change of the numbers: ``PYTHONPATH=src python tests/kernel_cases.py``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from equilibrist.analysis.camera import CameraSetup, MeasurementErrors
from equilibrist.design.paper import paper_gains, paper_slow_gains
from equilibrist.params import RobotParams
from equilibrist.registry import design_gains, engine_law
from equilibrist.sim import Sampling, simulate
from equilibrist.sim.controllers import ObserverFeedback
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.measurement import CameraMeasurement

DATA = Path(__file__).parent / "data" / "kernel_bits.json"
P = RobotParams()


def _starts(n: int, seed: int, scale: float = 0.02) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x0 = np.zeros((n, 6))
    x0[:, 0] = rng.uniform(-scale, scale, n)
    x0[:, 1] = rng.uniform(-0.05, 0.05, n)
    x0[:, 3] = rng.uniform(-0.05, 0.05, n)
    return x0


def _arrays(name: str, b) -> dict[str, np.ndarray]:
    out = {
        f"{name}.final": b.final_state,
        f"{name}.outcome": b.outcome,
        f"{name}.t_event": b.t_event,
    }
    if b.records is not None:
        out[f"{name}.records"] = b.records
    if getattr(b, "steps", None) is not None:
        out[f"{name}.steps"] = b.steps
    return out


def digest(a: np.ndarray) -> str:
    """SHA-256 of an array's dtype, shape and bytes (C order): equal iff the bits are."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def cases() -> dict[str, np.ndarray]:
    """Every case's arrays, by ``case.field``."""
    out: dict[str, np.ndarray] = {}
    k_slow = paper_slow_gains(P)
    k_lqr = design_gains("lqr", P)
    k_mid = paper_gains(P, [-3.0, -3.1, -3.2, -3.3, -3.4])
    rng = np.random.default_rng(7)
    errors = [
        MeasurementErrors(d_alpha=float(a), d_beta=float(b), dp_alpha=float(c), dbar_phi=float(d))
        for a, b, c, d in rng.normal(0.0, [1e-3, 1e-3, 0.02, 0.01], (96, 4))
    ]
    for method in ("rk4", "tsit5"):
        for ctl, k in (("slow", k_slow), ("lqr", k_lqr)):
            x0 = _starts(96, 1, 0.03 if ctl == "lqr" else 0.01)
            cont = Sampling(method=method)
            out |= _arrays(
                f"{method}.{ctl}.continuous",
                simulate(P, x0, gains=k, duration=3.0, sampling=cont, save_every=50),
            )
            samp = Sampling(rate=500.0, delay=1, quantization=0.01, method=method)
            out |= _arrays(
                f"{method}.{ctl}.sampled",
                simulate(P, x0, gains=k, duration=3.0, sampling=samp, save_every=50),
            )
            out |= _arrays(
                f"{method}.{ctl}.errors",
                simulate(P, x0, gains=k, duration=2.0, sampling=cont, errors=errors),
            )
        # a wide start: falls, floor, slips, rolled off among the outcomes
        wide = _starts(96, 3, 0.4)
        wide[:, 3] = np.random.default_rng(8).normal(0.0, 4.0, 96)
        wide[:, 4] = np.random.default_rng(9).normal(0.0, 4.0, 96)
        out |= _arrays(
            f"{method}.wide",
            simulate(P, wide, gains=k_slow, duration=2.0, sampling=Sampling(method=method)),
        )
    k, law = engine_law("self-tuning", P, rate=1000.0)
    x0 = _starts(64, 2, 0.02)
    out |= _arrays(
        "rk4.selftuning",
        simulate(P, x0, gains=k, law=law, duration=2.0, sampling=Sampling(rate=1000.0)),
    )
    camera = CameraSetup(z1=0.25, z2=0.75, h=2.0, k=1.0)
    meas = CameraMeasurement(P, camera, noise_std=1e-4, seed=5)
    out |= _arrays(
        "rk4.camera_noise",
        simulate_loop(
            P,
            _starts(32, 4, 0.005),
            ObserverFeedback(P, k_mid, rate=200.0),
            measurement=meas,
            duration=2.0,
            sampling=Sampling(rate=200.0),
            save_every=20,
            seed=5,
        ),
    )
    return out


if __name__ == "__main__":
    DATA.parent.mkdir(exist_ok=True)
    arrays = cases()
    DATA.write_text(json.dumps({k: digest(v) for k, v in arrays.items()}, indent=1) + "\n")
    for k, v in arrays.items():
        if k.endswith(".outcome"):
            print(k, np.bincount(v.astype(np.int64) + 1).tolist())
    print(f"{len(arrays)} arrays -> {DATA}")
