"""The command line's structure: a light start and commands that do not lean on each other.

* ``equilibrist --help`` and the refusal of a bad option import none of numpy, scipy,
  numba, matplotlib or the compiled core: the test looks at the modules a fresh
  interpreter holds after the call (what was imported, not how long it took, so machine
  load cannot make it pass or fail).
* No command module imports a private name (``_x``) of another ``cli`` module, and a
  command imports another command only where it is listed below (the shared option
  parsing is in ``cli/_common.py``).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import equilibrist.cli

HEAVY = ("numpy", "scipy", "numba", "matplotlib", "equilibrist.sim.core")

_PROBE = """
import json, sys
from equilibrist.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:  # --help and --version exit through argparse
    code = exc.code
heavy = sorted(m for m in sys.modules if m.split(".")[0] in {"numpy", "scipy", "numba",
               "matplotlib"} or m == "equilibrist.sim.core")
print(json.dumps({"code": code, "heavy": heavy}), file=sys.stderr)
"""


def _probe(argv: list[str]) -> tuple[dict, list[str]]:
    """Run ``main(argv)`` in a fresh interpreter: (its report, the other stderr lines)."""
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, *argv],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=Path(equilibrist.cli.__file__).parents[3],
    )
    lines = proc.stderr.strip().splitlines()
    return json.loads(lines[-1]), lines[:-1]


#: ``--help`` of the program and of every command (and the sub-commands' parsers).
HELP = [
    ["--help"],
    ["--version"],
    *(
        [*name.split(), "--help"]
        for name in (
            "demo",
            "reproduce",
            "params",
            "design",
            "simulate",
            "manoeuvre move",
            "region montecarlo",
            "compare",
            "robust",
            "robust-design",
            "experiment",
            "identify",
            "check",
            "commission",
            "export-c",
            "export-mjcf",
            "hil",
            "hil-client",
        )
    ),
]


@pytest.mark.parametrize("argv", HELP, ids=[" ".join(a) for a in HELP])
def test_help_imports_nothing_heavy(argv):
    report, _ = _probe(argv)
    assert report["code"] == 0
    assert report["heavy"] == [], f"`equilibrist {' '.join(argv)}` imported {report['heavy']}"


#: One bad option per command (unknown options, and values the parser refuses).
BAD = [
    ["nonsense"],
    ["demo", "--bogus"],
    ["reproduce", "--bogus"],
    ["params", "--bogus"],
    ["design", "--bogus"],
    ["simulate", "--bogus"],
    ["simulate", "--gains", "1,2"],
    ["manoeuvre", "move", "--to", "0"],
    ["manoeuvre", "tilt", "--alpha", "0.7"],
    ["region", "slice", "--x", "foo:0:1:3", "--y", "beta:0:1:3"],
    ["region", "bisect", "--direction", "alpha=0"],
    ["region", "montecarlo", "--box", "alpha=1"],
    ["compare", "--n-box", "x"],
    ["compare", "--scenarios", "moon"],
    ["robust", "--box", "alpha=2:1"],
    ["robust-design", "--bogus"],
    ["experiment", "--bogus"],
    ["identify", "log.csv", "--bogus"],
    ["export-c", "--rate", "100", "--bogus"],
    ["export-mjcf", "--bogus"],
    ["hil", "--bogus"],
    ["check", "--bogus"],
    ["commission", "--runs", "0"],
    ["hil-client", "127.0.0.1:9000", "--bogus"],
]


@pytest.mark.parametrize("argv", BAD, ids=[" ".join(a) for a in BAD])
def test_refusal_imports_nothing_heavy(argv):
    report, lines = _probe(argv)
    assert report["code"] == 2
    assert len(lines) == 1 and lines[0].startswith("equilibrist: error: "), lines
    assert report["heavy"] == [], f"`equilibrist {' '.join(argv)}` imported {report['heavy']}"


#: Values only the command checks (after parsing, before any work): the robot is made, so
#: numpy may be loaded, but not scipy, numba, matplotlib or the compiled core.
VALUE_BAD = [
    (["simulate", "--dt", "-1"], {"numpy"}),
    (["simulate", "--controller", "nope"], {"numpy"}),
    (["simulate", "--duration", "0"], {"numpy"}),
]


@pytest.mark.parametrize("argv, allowed", VALUE_BAD, ids=[" ".join(a) for a, _ in VALUE_BAD])
def test_value_refusal_imports_no_simulation(argv, allowed):
    report, lines = _probe(argv)
    assert report["code"] == 2
    assert len(lines) == 1 and lines[0].startswith("equilibrist: error: "), lines
    top = {m.split(".")[0] for m in report["heavy"]}
    assert top <= allowed and "equilibrist.sim.core" not in report["heavy"], report["heavy"]


def test_a_far_move_is_refused_without_the_simulation_package():
    report, lines = _probe(["manoeuvre", "move", "--to", "0.02"])
    assert report["code"] == 2 and len(lines) == 1 and "on the linear model (3.1)" in lines[0]
    # numpy and the linear model only: no scipy, no numba, no compiled core
    assert {m.split(".")[0] for m in report["heavy"]} <= {"numpy"}, report["heavy"]


# --------------------------------------------------------------------- imports between commands
CLI = Path(equilibrist.cli.__file__).parent
#: Modules of the package that are not commands.
SHARED = {"__init__", "_common"}


def _cli_imports(folder: Path = CLI) -> list[tuple[str, str, str, int]]:
    """(module, imported cli module, name, line) for every ``from .x import name``."""
    found = []
    for path in sorted(folder.glob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                if node.module is None:  # from . import x
                    for alias in node.names:
                        found.append((path.stem, alias.name, "*", node.lineno))
                else:
                    for alias in node.names:
                        found.append((path.stem, node.module, alias.name, node.lineno))
    return found


def _private_imports(found) -> list[str]:
    return [
        f"cli/{mod}.py:{line} imports {name} from cli.{other}"
        for mod, other, name, line in found
        if name.startswith("_") and other != mod
    ]


def _command_imports(found) -> list[str]:
    return [
        f"cli/{mod}.py:{line} imports {name} from command cli.{other}"
        for mod, other, name, line in found
        if mod not in SHARED and other not in SHARED
    ]


def test_no_cli_module_imports_a_private_name_of_another():
    assert _private_imports(_cli_imports()) == []


def test_commands_do_not_import_each_other():
    # none at all: what two commands share lives in cli/_common.py (loop_setup too)
    assert _command_imports(_cli_imports()) == []


def test_every_command_is_probed():
    names = {c.__name__.rsplit(".", 1)[1].replace("_", "-") for c in equilibrist.cli.COMMANDS}
    assert names <= {a[0] for a in HELP} and names <= {a[0] for a in BAD}


def test_the_checks_see_the_imports(tmp_path):
    """The scan finds what it must refuse (so the two tests above can fail): a package
    whose manoeuvre imports from simulate, as it did before loop_setup moved."""
    found = _cli_imports()
    assert any(o == "_common" for _, o, _, _ in found)
    (tmp_path / "_common.py").write_text("def loop_setup(): ...\n")
    (tmp_path / "simulate.py").write_text("from ._common import loop_setup\n")
    (tmp_path / "manoeuvre.py").write_text(
        "from ._common import loop_setup\nfrom .simulate import _helper, loop_setup\n"
    )
    found = _cli_imports(tmp_path)
    assert _command_imports(found) == [
        "cli/manoeuvre.py:2 imports _helper from command cli.simulate",
        "cli/manoeuvre.py:2 imports loop_setup from command cli.simulate",
    ]
    assert _private_imports(found) == ["cli/manoeuvre.py:2 imports _helper from cli.simulate"]
