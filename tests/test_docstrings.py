"""Every example in a docstring of the package runs and prints what it says.

The equivalent of ``pytest --doctest-modules`` over the installed package, inside the
default test run: one test per module that has examples.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import equilibrist


def _modules() -> list[str]:
    names = [equilibrist.__name__]
    for info in pkgutil.walk_packages(equilibrist.__path__, prefix="equilibrist."):
        if info.name.endswith("__main__"):
            continue  # running it would run the command line
        names.append(info.name)
    return names


def _with_examples() -> list[str]:
    finder = doctest.DocTestFinder()
    out = []
    for name in _modules():
        module = importlib.import_module(name)
        if any(t.examples for t in finder.find(module, name)):
            out.append(name)
    return out


MODULES = _with_examples()


def test_the_package_has_examples():
    # the engine, the loop, the stepper, the registry, the voltage rule, the designs
    for name in (
        "equilibrist.sim.engine",
        "equilibrist.sim.loop",
        "equilibrist.sim.stepper",
        "equilibrist.sim.core",
        "equilibrist.registry",
        "equilibrist.design.lqr",
    ):
        assert name in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
