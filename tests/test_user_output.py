"""No Python internals in what a user reads (issue 22 item 21).

The printed output, the error lines and the text files of many commands and of every
refusal in test_cli's malformed-input table are scanned for ``np.float64(``, ``None``, raw dicts
``{'``, object reprs ``<... object at 0x``, dataclass reprs ``Sampling(dt=...)`` and
``array(``. Values in messages go through :func:`equilibrist.fmt.fmt`.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from equilibrist.cli import main
from equilibrist.fmt import fmt, plain

INTERNALS = {
    "numpy scalar repr": re.compile(r"\bnp\.(float|int|uint|bool|str)_?\d*\("),
    "None": re.compile(r"\bNone\b"),
    "raw dict": re.compile(r"\{'"),
    "object repr": re.compile(r"<[\w.]+ object at 0x"),
    "dataclass repr": re.compile(r"\b[A-Z][A-Za-z]+\([a-z_0-9]+=[^)]"),
    "array repr": re.compile(r"\barray\(\["),
}
TEXT_FILES = {".json", ".md", ".csv", ".toml", ".txt"}


#: in printed output (not in the JSON files, where it belongs): a raw JSON object
PRINTED = {"raw JSON": re.compile(r'\{"')}


def internals(text: str, *, printed: bool = False) -> list[str]:
    """Each pattern found in ``text``, with its line (``printed``: also raw JSON)."""
    found = []
    patterns = {**INTERNALS, **(PRINTED if printed else {})}
    for line in text.splitlines():
        for name, pattern in patterns.items():
            if pattern.search(line):
                found.append(f"{name}: {line.strip()[:300]}")
    return found


def test_the_patterns_catch_each_kind():
    assert internals("`x` must be > 0: np.float64(0.5)")
    assert internals("sensor errors None, spread None")
    assert internals("errors {'bias': 0.1}")
    assert internals("<equilibrist.sim.Sampling object at 0x7f00>")
    assert internals('"sampling": "Sampling(dt=0.001, rate=200.0)"')
    assert not internals("`--rate` must be > 0 Hz: -1; rows 0.5 [0.25, 1]; none")
    assert internals('tilt: {"alpha": 0.002}', printed=True) and not internals('{"a": 1}')


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (np.float64(0.5), "0.5"),
        (np.int64(3), "3"),
        (None, "none"),
        (np.array(2.0), "2.0"),
        (float("nan"), "nan"),
        (-float("inf"), "-inf"),
        ({"a": np.float64(1.5), "b": None}, "a = 1.5, b = none"),
        ([np.float32(0.25), 2], "[0.25, 2]"),
        ("camera", "'camera'"),
        (1e-300, "1e-300"),
        (0.1 + 0.2, "0.30000000000000004"),
        (np.bool_(True), "true"),
        (object(), "object"),
    ],
)
def test_fmt_writes_values_as_a_user_reads_them(value, text):
    assert fmt(value) == text
    assert not internals(fmt(value))


def test_plain_makes_json_ready_values():
    got = plain({"a": np.float64(0.5), "b": np.arange(2), "c": (np.int8(1), None), "d": object()})
    assert got == {"a": 0.5, "b": [0, 1], "c": [1, None], "d": "object"}
    assert type(got["a"]) is float and type(got["b"][0]) is int


def _outputs(tmp_path: Path, capsys, argv: list[str]) -> tuple[int, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    text = [f"$ {' '.join(argv)} -> {code}"]
    text += [f"printed: {hit}" for hit in internals(out + err, printed=True)]
    text += [out, err]
    for path in sorted(tmp_path.rglob("*")):
        if path.is_file() and path.suffix in TEXT_FILES and path.stat().st_size < 5_000_000:
            text.append(path.read_text(errors="replace"))
    return code, "\n".join(text)


FAST = "--rate 250 --dt 0.004 --no-progress"
#: commands that run (exit 0), at a small size
COMMANDS = {
    "reproduce": "reproduce",
    "params": "params",
    "design": "design",
    "simulate": "simulate --duration 1 --no-plot --measurement camera --rate 100",
    "simulate-noise": "simulate --duration 1 --no-plot --rate 200 --measurement camera "
    "--noise 1e-4 --estimator observer --log r.csv",
    "slice": f"region slice --x alpha:-0.002:0.002:3 --y beta:0:0.01:2 --duration 4 {FAST}",
    "bisect": f"region bisect --direction alpha=1 --duration 4 {FAST}",
    "montecarlo": f"region montecarlo --n 8 --duration 4 --tolerance 0.1 {FAST}",
    "robust": "robust --n 8 --controllers lqr,paper-slow --sweep 0.1 --sweep-n 8 "
    "--margins-n 4 --duration 4 --camera --rate 250 --no-progress",
    "compare": "compare --controllers paper-slow,lqr --scenarios ideal,bias --n-box 8 "
    "--n-box-loop 1 --duration 4 --loop-duration 1 --no-progress",
    "manoeuvre": "manoeuvre tilt --alpha 0.002 --hold 0.3 --no-plot",
    "export-c": "export-c --rate 200",
    "export-mjcf": "export-mjcf",
}


@pytest.mark.slow
def test_commands_print_and_write_no_python_internals(tmp_path, capsys, monkeypatch):
    found = []
    for name, command in COMMANDS.items():
        work = tmp_path / name
        work.mkdir()
        monkeypatch.chdir(work)
        writes = name not in ("reproduce", "params", "design")
        argv = [*command.split(), *(["--out", "o"] if writes else [])]
        code, text = _outputs(work, capsys, argv)
        assert code == 0, text
        found += [f"{name}: {hit}" for hit in internals(text)]
        found += [f"{name}: {line}" for line in text.splitlines() if line.startswith("printed: ")]
    assert found == [], "\n".join(found)


@pytest.mark.slow
def test_refusals_print_no_python_internals(tmp_path, capsys):
    from .test_cli import _cases

    work = tmp_path / "work"
    work.mkdir()
    found = []
    cwd = os.getcwd()
    try:
        os.chdir(work)
        for name, argv in _cases(tmp_path):
            if name == "demo":
                continue  # the demo's refusals are its robot's: the same as design's
            main([*argv, "--no-progress"] if name in ("robust", "compare") else argv)
            out, err = capsys.readouterr()
            found += [f"{' '.join(argv)}: {hit}" for hit in internals(out + err, printed=True)]
    finally:
        os.chdir(cwd)
    assert found == [], "\n".join(found)
