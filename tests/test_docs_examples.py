"""Every code block in README.md and docs/ runs (issue 22 item 18).

Each fenced block is one of:

* ``python``: executed, the blocks of one page in order in one namespace, in a
  temporary folder holding a copy of examples/ (so ``examples/identification/prior.toml``
  resolves as it does from the repository root);
* commands of this project (``bash``, ``console``, or an unlabelled block whose lines start
  with ``$ equilibrist`` or ``equilibrist``): run with bash in the same folder, where
  ``equilibrist`` is this checkout's CLI at a small size (``SMALL`` below caps run lengths,
  grid sizes and robot counts, and runs ``--workers`` serially; the code path is the one
  the page shows). A console block
  (``$`` prompts) must exit as it shows: 2 with the shown ``equilibrist: error:`` line
  word for word, else 0 with every ``wrote FILE`` written;
* data or printed output (toml, bibtex, text without prompts, listings): not code;
* marked not run: the line before it says ``(not run by the docs test: REASON)``, visible
  on the page, with the reason.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^(\s*)```(\w*)\s*$")
NOT_RUN = re.compile(r"\(not run by the docs test: ([^)]+)\)")
DATA_LANGS = {"toml", "bibtex", "json", "csv", "text", "ini", "yaml"}
COMMAND_LANGS = {"bash", "console", "sh", "shell", ""}

#: The small size the command blocks run at in CI: each option's value is capped (an
#: option the block does not give is not added). ``AXIS`` caps the point count of a
#: ``name:lo:hi:n`` axis. The numbers a page quotes at full size are checked by the tests
#: of each command and by test_docs_numbers.py, not here.
SMALL = {
    "--duration": 8.0,
    "--n": 40,
    "--sweep-n": 40,
    "--margins-n": 10,
    "--n-box": 20,
    "--n-box-loop": 4,
    "--robust-n": 20,
    "--robots": 3,
    "--linear-robots": 20,
    "--trials": 1,
}
AXIS = 6
#: options dropped with their value: ``--workers N`` starts a local Dask cluster, whose
#: outcomes are bit-identical to the serial run (tests/test_runner.py checks that); one
#: cluster per docs block would cost more than the block and fail on a loaded machine
DROP = {"--workers"}
#: sizes a command takes by default, given at the small size when the block does not
#: give them (command words -> options)
ADD = {
    "region slice": {"--x": "alpha:-0.02:0.02:6", "--y": "beta:-0.2:0.2:6"},
    "region montecarlo": {"--n": "40"},
    "experiment": {"--robots": "3", "--linear-robots": "20", "--no-progress": None},
    "region table": {"--duration": "8"},
    "robust": {"--n": "40", "--sweep": "0.1,0.3", "--sweep-n": "40", "--margins-n": "10"},
    "compare": {
        "--controllers": "paper-slow,lqr",
        "--n-box": "20",
        "--duration": "8",
    },
}
#: commands whose --duration is the experiment's own length: kept (the identification
#: needs the designed 60 s run), their other sizes still capped
KEEP_DURATION = {"simulate", "identify", "experiment", "hil", "manoeuvre"}


@dataclass(frozen=True)
class Block:
    page: Path
    line: int
    lang: str
    text: str
    marker: str | None

    @property
    def where(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"

    @property
    def kind(self) -> str:
        lines = [ln for ln in self.text.splitlines() if ln.strip()]
        if self.lang == "python":
            return "python"
        if any(ln.lstrip().startswith("$ ") for ln in lines):
            return "console"
        first = next((ln for ln in lines if not ln.lstrip().startswith("#")), "")
        if self.lang in COMMAND_LANGS and re.match(
            r"(equilibrist|pip|python3?|PYTHONPATH=\S+ python)\b", first.strip()
        ):
            return "commands"
        if self.lang in DATA_LANGS or self.lang in COMMAND_LANGS:
            return "data"
        return "unknown"


def _blocks(page: Path) -> list[Block]:
    lines = page.read_text().splitlines()
    out, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, lang = m.group(1), m.group(2)
        j = i + 1
        while not re.match(rf"^{indent}```\s*$", lines[j]):
            j += 1
        before = "\n".join(lines[max(0, i - 2) : i])
        found = NOT_RUN.search(before)
        body = textwrap.dedent("\n".join(lines[i + 1 : j]))
        out.append(Block(page, i + 1, lang, body, found.group(1).strip() if found else None))
        i = j + 1
    return out


ALL = [b for page in PAGES for b in _blocks(page)]
RUN = [b for b in ALL if b.kind in ("python", "console", "commands") and b.marker is None]

SHIM = """\
import re, sys
sys.path.insert(0, {src!r})
SMALL, AXIS, KEEP, ADD, DROP = {small!r}, {axis!r}, {keep!r}, {add!r}, {drop!r}
argv = sys.argv[1:]
for option in DROP:
    while option in argv:
        k = argv.index(option)
        del argv[k : k + 2]
words = argv[:2] if len(argv) > 1 and not argv[1].startswith("-") else argv[:1]
for option, value in ADD.get(" ".join(words), {{}}).items():
    if option not in argv:
        argv = [*argv, option] + ([] if value is None else [value])
if argv and argv[0] in KEEP:
    SMALL = {{k: v for k, v in SMALL.items() if k != "--duration"}}
out = []
for i, a in enumerate(argv):
    key, eq, val = a.partition("=")
    prev = argv[i - 1] if i else ""
    if eq and key in SMALL:
        a = key + "=" + repr(type(SMALL[key])(min(float(val), SMALL[key])))
    elif prev in SMALL and not a.startswith("--"):
        a = str(type(SMALL[prev])(min(float(a), SMALL[prev])))
    elif re.fullmatch(r"[a-z_]+:[-+.e0-9]+:[-+.e0-9]+:[0-9]+", a):
        head, n = a.rsplit(":", 1)
        a = head + ":" + str(min(int(n), AXIS))
    out.append(a)
from equilibrist.cli import main
sys.exit(main(out))
"""


@pytest.fixture(scope="module")
def bindir(tmp_path_factory):
    """A PATH folder whose ``equilibrist`` is this checkout's CLI at the small size."""
    folder = tmp_path_factory.mktemp("bin")
    shim = folder / "equilibrist"
    shim.write_text(
        f"#!{sys.executable}\n"
        + SHIM.format(
            src=str(ROOT / "src"), small=SMALL, axis=AXIS, keep=KEEP_DURATION, add=ADD, drop=DROP
        )
    )
    shim.chmod(0o755)
    (folder / "python").symlink_to(sys.executable)
    return folder


@pytest.fixture(scope="module")
def workdirs(tmp_path_factory):
    """One folder per page, holding a copy of examples/ (blocks of a page share it)."""
    made: dict[Path, Path] = {}

    def get(page: Path) -> Path:
        if page not in made:
            folder = tmp_path_factory.mktemp(page.stem)
            shutil.copytree(ROOT / "examples", folder / "examples")
            made[page] = folder
        return made[page]

    return get


def _env(bindir: Path) -> dict[str, str]:
    return {
        **os.environ,
        "PATH": f"{bindir}{os.pathsep}{os.environ['PATH']}",
        "PYTHONPATH": os.pathsep.join(
            filter(None, [str(ROOT / "src"), os.environ.get("PYTHONPATH")])
        ),
        "MPLBACKEND": "Agg",
        "COLUMNS": "200",
    }


def _console_steps(text: str) -> list[tuple[str, list[str]]]:
    """``$ command`` (with ``\\`` continuations) and the output lines shown after it."""
    steps: list[tuple[str, list[str]]] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].rstrip()
        if line.startswith("$ "):
            cmd = line[2:]
            while cmd.endswith("\\") and i + 1 < len(lines):
                i += 1
                cmd = cmd[:-1] + " " + lines[i].strip()
            steps.append((cmd, []))
        elif steps:
            steps[-1][1].append(line)
        i += 1
    return steps


def _joined_error(shown: list[str]) -> str | None:
    """The shown ``equilibrist: error:`` message, its wrapped lines joined."""
    for k, line in enumerate(shown):
        if line.startswith("equilibrist: error:"):
            rest = [ln.strip() for ln in shown[k + 1 :] if ln.strip()]
            return " ".join([line.strip(), *rest])
    return None


def _run_console(block: Block, cwd: Path, env: dict[str, str]) -> None:
    for cmd, shown in _console_steps(block.text):
        if cmd.rstrip().endswith("&"):
            pytest.fail(f"{block.where}: background command {cmd!r}: mark the block not run")
        proc = subprocess.run(["bash", "-c", cmd], cwd=cwd, env=env, capture_output=True, text=True)
        error = _joined_error(shown)
        if error is not None:
            got = proc.stderr.strip().splitlines()
            assert proc.returncode == 2, f"{block.where}: `{cmd}` exited {proc.returncode}"
            assert got and got[-1] == error, (
                f"{block.where}: `{cmd}` prints\n  {got[-1] if got else ''}\n"
                f"the page shows\n  {error}"
            )
            continue
        assert proc.returncode == 0, f"{block.where}: `{cmd}`\n{proc.stderr[-3000:]}"
        for line in shown:
            if line.startswith("wrote "):
                assert (cwd / line[len("wrote ") :].strip()).exists(), f"{block.where}: {line}"


def _run_commands(block: Block, cwd: Path, env: dict[str, str]) -> None:
    script = "set -euo pipefail\n" + block.text
    proc = subprocess.run(["bash", "-c", script], cwd=cwd, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, f"{block.where}:\n{block.text}\n{proc.stderr[-3000:]}"


def test_every_block_is_classified_and_every_skip_has_a_reason():
    unknown = [f"{b.where} [{b.lang}]" for b in ALL if b.kind == "unknown"]
    assert unknown == []
    assert all(b.marker for b in ALL if b.marker is not None)
    # the markers are few (installs, benchmarks, the two-process HIL session, repeats) and say
    # why; the rest runs
    marked = [b.where for b in ALL if b.marker is not None]
    assert len(marked) <= 8, marked
    assert len(RUN) >= 25, len(RUN)


def test_the_console_parser_reads_prompts_continuations_and_wrapped_errors():
    steps = _console_steps(
        "$ equilibrist a \\\n      --b 1\nwrote x/y\n$ equilibrist c\n"
        "equilibrist: error: `--c` must be\n   > 0: -1\n"
    )
    assert steps[0] == ("equilibrist a  --b 1", ["wrote x/y"])
    assert _joined_error(steps[1][1]) == "equilibrist: error: `--c` must be > 0: -1"


@pytest.mark.slow
@pytest.mark.parametrize(
    "page", sorted({b.page for b in RUN}), ids=lambda p: str(p.relative_to(ROOT))
)
def test_page_examples_run(page, bindir, workdirs, monkeypatch):
    cwd = workdirs(page)
    env = _env(bindir)
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict[str, object] = {"__name__": "__docs__"}
    for block in (b for b in RUN if b.page == page):
        if block.kind == "python":
            code = compile(block.text, block.where, "exec")
            exec(code, namespace)
        elif block.kind == "console":
            _run_console(block, cwd, env)
        else:
            _run_commands(block, cwd, env)


INLINE = re.compile(r"`(equilibrist [^`]+)`")
#: an inline span with options is a command, unless it is a pattern: alternatives,
#: optional parts, placeholders in capitals
PATTERN = re.compile(r"[|/\[\]]|\b[A-Z]{2,}\b|\.\.\.")


#: inline commands a page shows being refused (the refusal is the point)
SHOWN_REFUSED = {"equilibrist simulate --bogus"}


def _inline_commands():
    for page in PAGES:
        for k, line in enumerate(page.read_text().splitlines(), 1):
            for m in INLINE.finditer(line):
                if " --" in m.group(1) and not PATTERN.search(m.group(1)):
                    yield f"{page.relative_to(ROOT)}:{k}", m.group(1)


@pytest.mark.parametrize(("where", "command"), sorted(set(_inline_commands())))
def test_inline_commands_parse(where, command, capsys):
    """Every literal ``equilibrist ...`` in the prose names options the command has."""
    import shlex

    from equilibrist.cli import _join_list_values, build_parser

    if command in SHOWN_REFUSED:
        return
    argv = _join_list_values(shlex.split(command)[1:])
    for _ in range(2):
        try:
            build_parser().parse_args(argv)
            return
        except SystemExit as stop:
            if stop.code == 0:  # --help
                return
            pytest.fail(f"{where}: `{command}`: {capsys.readouterr().err.strip()}")
        except Exception as stop:  # the CLI raises UsageError
            missing = re.findall(r"(--[a-z-]+)", str(stop).split("are required:")[-1])
            if "are required" not in str(stop) or not missing:
                pytest.fail(f"{where}: `{command}`: {stop} {capsys.readouterr().err.strip()}")
            # prose naming an option of a command, not a whole command line: give the
            # required options a value and check the rest
            argv = [*argv, *[x for m in missing for x in (m, "1")]]
    pytest.fail(f"{where}: `{command}` does not parse")
