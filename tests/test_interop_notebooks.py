"""The example notebooks in examples/ execute without error.

How fast they run is not asserted here (tests never assert wall-clock budgets;
benchmarks measure speed). ``HANG_GUARD_S`` only stops a cell that never returns.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip(
    "nbformat", reason="notebook checks need nbformat, nbclient and ipykernel"
)
nbclient = pytest.importorskip("nbclient", reason="notebook checks need nbclient and ipykernel")
pytest.importorskip("ipykernel", reason="notebook checks need an ipykernel to run the code")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SRC = Path(__file__).resolve().parents[1] / "src"
NOTEBOOKS = sorted(EXAMPLES.glob("*.ipynb"))
#: Hang guard per cell, s: not a speed assertion. A cell takes 1-13 s with cold numba
#: compiles; 600 s is far beyond any loaded machine and only stops a cell that never ends.
HANG_GUARD_S = 600


def test_the_three_notebooks_are_there():
    assert [p.stem for p in NOTEBOOKS] == [
        "01_reproduce_the_paper",
        "02_design_your_own_robot",
        "03_compare_controllers",
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path, tmp_path, monkeypatch):
    # the kernel runs in tmp_path (notebook 2 writes a TOML file there) and must import
    # this checkout's package even when it is not installed
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join(filter(None, [str(SRC), os.environ.get("PYTHONPATH")]))
    )
    monkeypatch.setenv("MPLBACKEND", "Agg")
    book = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        book,
        timeout=HANG_GUARD_S,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [
        o
        for c in book.cells
        if c.cell_type == "code"
        for o in c.outputs
        if o.output_type == "error"
    ]
    assert not errors
