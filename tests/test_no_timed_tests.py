"""Tests never assert wall-clock budgets (issue 22 item 19).

Speed is measured in benchmarks/, side by side with the peers; a unit test that fails
because a loaded machine ran slowly says nothing about the code. A test may stop a hang
(``conftest.hang_guard`` or a generous deadline), and then says so in a comment.
"""

from __future__ import annotations

import re
from pathlib import Path

TESTS = Path(__file__).resolve().parent
CLOCKS = re.compile(r"\btime\.(perf_counter|time|monotonic|process_time)(_ns)?\(|\bperf_counter\(")


def _clock_reads():
    for path in sorted(TESTS.rglob("*.py")):
        if path.name == Path(__file__).name:
            continue
        lines = path.read_text().splitlines()
        for i, line in enumerate(lines):
            if CLOCKS.search(line):
                yield path.name, i + 1, lines[max(0, i - 3) : i + 1]


def test_no_test_reads_the_clock_except_as_a_documented_hang_guard():
    timed = [
        f"{name}:{lineno}: {context[-1].strip()}"
        for name, lineno, context in _clock_reads()
        if not any("hang guard" in line for line in context)
    ]
    assert timed == [], "wall-clock budgets in tests:\n" + "\n".join(timed)


def test_the_scan_finds_a_timed_assertion():
    sample = "t0 = time.perf_counter()\nrun()\nassert time.perf_counter() - t0 < 5\n"
    assert len(CLOCKS.findall(sample)) == 2
