"""The compiled core of two source trees timed side by side in one run (A/B).

For a change of the kernel that must keep its speed (issue 23: the kernel as a
package): each round runs one process per tree, in turn A B A B ..., each process
timing the same batches (best of ``--reps``); the table shows the best of the rounds,
the ratio B/A per batch and the load average (other jobs share the machine).  Every
process loads its tree's compiled core from numba's cache (a warm-up call first).

Wall-clock ratios on a shared machine move with the load; ``--instructions`` counts
instructions instead (valgrind's callgrind, a count that does not depend on the load):
each tree runs once (the two at the same time) under callgrind with instrumentation off, one thread
(numba's and BLAS's); after a warm-up call per batch (compile or cache load
excluded) a client request (a small helper compiled from ``valgrind/callgrind.h``)
counts the instructions of a 1-step call and of a ``--steps`` call, twice each (the
second pair is used); their difference over ``N * (steps - 1)`` is the cost of one
trajectory-step (of simulated 1 ms: one RK4 step; Tsit5 chooses its own steps, much
longer, and runs 10x as long), with the call's fixed costs taken out.  Under valgrind
numba compiles for the CPU valgrind presents (its own cache entries, a first run
compiles), so the counts compare the two trees' code for that CPU.  It needs valgrind and a C
compiler and takes several minutes per tree (the uninstrumented start-up).

Run::

    git worktree add /tmp/oldtree e0d8fe9
    PYTHONPATH=src python benchmarks/bench_kernel_ab.py /tmp/oldtree/src src
    PYTHONPATH=src python benchmarks/bench_kernel_ab.py /tmp/oldtree/src src --instructions
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
from equilibrist.design.paper import paper_slow_gains
from equilibrist.params import RobotParams
from equilibrist.registry import design_gains
from equilibrist.sim import Sampling, simulate

n, duration, reps = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
p = RobotParams()
rng = np.random.default_rng(0)
x0 = np.zeros((n, 6))
x0[:, 0] = rng.uniform(-0.01, 0.01, n)
x0[:, 3] = rng.uniform(-0.002, 0.002, n)
gains = {"paper-slow": paper_slow_gains(p), "lqr": design_gains("lqr", p)}
cases = {
    "rk4 paper-slow continuous": ("paper-slow", Sampling()),
    "rk4 lqr continuous": ("lqr", Sampling()),
    "rk4 paper-slow 1 kHz": ("paper-slow", Sampling(rate=1000.0)),
    "tsit5 paper-slow continuous": ("paper-slow", Sampling(method="tsit5")),
    "tsit5 lqr continuous": ("lqr", Sampling(method="tsit5")),
    "tsit5 lqr 1 kHz": ("lqr", Sampling(rate=1000.0, method="tsit5")),
}
out = {}
for name, (law, s) in cases.items():
    kw = dict(gains=gains[law], duration=duration, sampling=s, convergence=None)
    simulate(p, x0[:64], **{**kw, "duration": 0.01})  # load the compiled core
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        b = simulate(p, x0, **kw)
        best = min(best, time.perf_counter() - t)
    out[name] = (best, float(np.abs(b.final_state).sum()))
print(json.dumps(out))
"""


HELPER = r"""
#include <valgrind/callgrind.h>
void cg_start(void) { CALLGRIND_START_INSTRUMENTATION; CALLGRIND_ZERO_STATS; }
void cg_stop(const char *name) { CALLGRIND_DUMP_STATS_AT(name); CALLGRIND_STOP_INSTRUMENTATION; }
"""

CHILD_CG = r"""
import ctypes, sys
import numpy as np
from equilibrist.design.paper import paper_slow_gains
from equilibrist.params import RobotParams
from equilibrist.registry import design_gains, engine_law
from equilibrist.sim import Sampling, simulate

cg = ctypes.CDLL(sys.argv[1])
n, steps = int(sys.argv[2]), int(sys.argv[3])
p = RobotParams()
rng = np.random.default_rng(0)
x0 = np.zeros((n, 6))
x0[:, 0] = rng.uniform(-0.01, 0.01, n)
x0[:, 3] = rng.uniform(-0.002, 0.002, n)
k_st, law = engine_law("self-tuning", p, rate=1000.0)
cases = {
    "rk4 paper-slow continuous": dict(gains=paper_slow_gains(p), sampling=Sampling()),
    "rk4 lqr 1 kHz": dict(gains=design_gains("lqr", p), sampling=Sampling(rate=1000.0)),
    "tsit5 paper-slow continuous": dict(
        gains=paper_slow_gains(p), sampling=Sampling(method="tsit5")
    ),
    "self-tuning 1 kHz": dict(gains=k_st, law=law, sampling=Sampling(rate=1000.0)),
}
for i, (name, kw) in enumerate(cases.items()):
    simulate(p, x0, duration=0.01, convergence=None, **kw)  # compile or load from the cache
    long = 10 * steps - 9 if name.startswith("tsit5") else steps  # its steps are long
    for rep in range(2):  # the first pair also warms Python-level caches
        for d in (1, long):
            cg.cg_start()
            simulate(p, x0, duration=d * 1e-3, convergence=None, **kw)
            cg.cg_stop(f"{i}|{name}|{d}|{rep}".encode())
"""


def instructions(src: str, n: int, steps: int) -> dict[str, float]:
    """Instructions per trajectory-step of each batch of ``CHILD_CG`` for tree ``src``."""
    if shutil.which("valgrind") is None:
        raise SystemExit("--instructions needs valgrind (apt-get install valgrind)")
    with tempfile.TemporaryDirectory() as tmp:
        c, lib = Path(tmp, "cg.c"), Path(tmp, "libcg.so")
        c.write_text(HELPER)
        subprocess.run(["cc", "-O2", "-shared", "-fPIC", "-o", lib, c], check=True)
        out = Path(tmp, "cg.out")
        env = {**os.environ, "PYTHONPATH": src, "PYTHONHASHSEED": "0"}
        # one thread everywhere: a BLAS thread spinning after scipy's last call would be
        # counted with the kernel's instructions
        for var in (
            "NUMBA_NUM_THREADS",
            "OPENBLAS_NUM_THREADS",
            "OMP_NUM_THREADS",
            "MKL_NUM_THREADS",
        ):
            env[var] = "1"
        cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no"]
        cmd += [f"--callgrind-out-file={out}", sys.executable, "-c", CHILD_CG]
        subprocess.run(
            [*cmd, str(lib), str(n), str(steps)], env=env, check=True, capture_output=True
        )
        counts: dict[tuple[str, int], int] = {}
        for f in Path(tmp).glob("cg.out.*"):
            text = f.read_text()
            trig = re.search(r"Client Request: (\d+)\|(.+?)\|(\d+)\|(\d+)", text)
            total = re.search(r"^summary: (\d+)", text, re.M)
            if trig and total and trig.group(4) == "1":
                counts[(trig.group(1) + "|" + trig.group(2), int(trig.group(3)))] = int(
                    total.group(1)
                )
    out = {}
    for (k, d), total in sorted(counts.items()):
        if d > 1:
            out[k.split("|", 1)[1]] = (total - counts[(k, 1)]) / (n * (d - 1))
    return out


def main_instructions(a: str, b: str, n: int, steps: int) -> None:
    with ThreadPoolExecutor(2) as pool:  # the two trees' processes side by side
        ia, ib = pool.map(lambda src: instructions(src, n, steps), (a, b))
    print(
        f"instructions per trajectory-step (callgrind, 1 thread, {n} trajectories, "
        f"{steps} steps minus 1 step of 1 ms; tsit5 {10 * steps - 9} ms)"
    )
    print(f"A = {a}\nB = {b}")
    print(f"{'batch':30s} {'A':>9s} {'B':>9s} {'B/A':>7s}")
    for name in ia:
        print(f"{name:30s} {ia[name]:9.1f} {ib[name]:9.1f} {ib[name] / ia[name]:7.4f}")


def child(src: str, n: int, duration: float, reps: int) -> dict:
    env = {**os.environ, "PYTHONPATH": src}
    r = subprocess.run(
        [sys.executable, "-c", CHILD, str(n), str(duration), str(reps)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", help="source folder A (the reference: before)")
    ap.add_argument("b", help="source folder B (after)")
    ap.add_argument("--n", type=int, default=8192)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument(
        "--instructions",
        action="store_true",
        help="count instructions per trajectory-step under callgrind instead of timing",
    )
    ap.add_argument("--steps", type=int, default=1001, help="with --instructions: steps a call")
    ap.add_argument("--cg-n", type=int, default=64, help="with --instructions: trajectories")
    args = ap.parse_args()
    if args.instructions:
        main_instructions(args.a, args.b, args.cg_n, args.steps)
        return
    best: dict[str, dict[str, float]] = {"a": {}, "b": {}}
    check: dict[str, dict[str, float]] = {"a": {}, "b": {}}
    loads = [os.getloadavg()[0]]
    for _ in range(args.rounds):
        for side, src in (("a", args.a), ("b", args.b)):
            for name, (t, s) in child(src, args.n, args.duration, args.reps).items():
                best[side][name] = min(best[side].get(name, float("inf")), t)
                check[side][name] = s
            loads.append(os.getloadavg()[0])
    print(
        f"{args.n} trajectories x {args.duration:g} s, best of {args.reps} x {args.rounds} rounds"
    )
    print(f"A = {args.a}\nB = {args.b}")
    lo, hi = min(loads), max(loads)
    print(f"load average (1 min) during the run: {lo:.1f} to {hi:.1f}, {os.cpu_count()} cores")
    print(f"{'batch':30s} {'A, s':>8s} {'B, s':>8s} {'B/A':>6s}  same final states")
    for name in best["a"]:
        a, b = best["a"][name], best["b"][name]
        same = check["a"][name] == check["b"][name]
        print(f"{name:30s} {a:8.3f} {b:8.3f} {b / a:6.2f}  {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
