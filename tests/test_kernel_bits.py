"""The compiled core computes the same bits as before it became a package.

``tests/data/kernel_bits.json`` holds the SHA-256 digests of the final states,
outcomes, event times, records and step counts of seeded batches through every path of
the core (RK4 and Tsit5; continuous and sampled with delay and quantization; the
paper's slow law and LQR; measurement errors; wide starts that end by floor, lift and
slip; the self-tuning law; the camera with noise and an observer in the Python loop),
as ``sim/_kernel.py`` of commit e0d8fe9 computed them (``tests/kernel_cases.py``).
Bit-identity holds on the same platform: IEEE arithmetic without fast-math, the same
operations in the same order, and libm only for log/exp in the step controller.
"""

from __future__ import annotations

import json

import pytest

from .kernel_cases import DATA, cases, digest


@pytest.mark.slow
def test_every_path_gives_the_recorded_bits():
    expected = json.loads(DATA.read_text())
    got = {name: digest(a) for name, a in cases().items()}
    assert sorted(got) == sorted(expected)
    changed = [name for name in expected if got[name] != expected[name]]
    assert not changed, f"arrays with other bits than recorded: {changed}"
