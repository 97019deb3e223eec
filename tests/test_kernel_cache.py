"""The compiled core's disk cache follows every kernel file, and the compile notice
knows every method.

numba stamps a cached function with a hash of the file that defines it only; the
kernel's locators add :data:`~equilibrist.sim.kernel.jit.SOURCE_KEY`, a hash of every
kernel file (``sim/kernel/jit.py``), so an edit of one file invalidates the cached code
of functions in the others that inline it."""

from __future__ import annotations

import importlib.util
import shutil

import numba

from equilibrist.design.paper import paper_slow_gains
from equilibrist.params import RobotParams
from equilibrist.sim import Sampling, simulate
from equilibrist.sim.core import compiled_ready
from equilibrist.sim.kernel import jit, rk4, tsit5


def test_the_key_follows_every_kernel_file(tmp_path):
    files = jit._source_files()
    names = {f.name for f in files}
    assert {"physics.py", "lanes.py", "rk4.py", "tsit5.py", "selftuning.py"} <= names
    copies = []
    for f in files:
        copies.append(tmp_path / f.name)
        shutil.copy(f, copies[-1])
    assert jit.source_key(copies) == jit.SOURCE_KEY
    for c in copies:
        text = c.read_bytes()
        c.write_bytes(text + b"\n")
        assert jit.source_key(copies) != jit.SOURCE_KEY, c.name
        c.write_bytes(text)


def test_every_kernel_function_is_stamped_with_the_key():
    for d in (rk4.run_serial, rk4.run_workers, tsit5.run_serial, tsit5.run_workers):
        stamp = d._cache._impl.locator.get_source_stamp()
        assert stamp[1] == jit.SOURCE_KEY


def test_a_changed_key_makes_the_cached_code_stale(tmp_path, monkeypatch):
    # a jitted function in a file of its own, cached beside it
    (tmp_path / "probe_mod.py").write_text("def twice(x):\n    return 2.0 * x\n")
    spec = importlib.util.spec_from_file_location("probe_mod", tmp_path / "probe_mod.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr(numba.core.config, "CACHE_DIR", str(tmp_path / "cache"))
    compiled = jit.kernel_jit()(mod.twice)
    assert compiled(2.0) == 4.0
    assert jit.KernelCache(mod.twice)._cache_file._load_index()  # fresh in a new process
    monkeypatch.setattr(jit, "SOURCE_KEY", "another kernel")
    assert not jit.KernelCache(mod.twice)._cache_file._load_index()  # stale: recompiles
    assert not jit.is_cached(jit.kernel_jit()(mod.twice))


def test_the_compile_notice_knows_each_method():
    gains = paper_slow_gains(RobotParams())
    simulate(RobotParams(), [0.01, 0, 0, 0, 0, 0], gains=gains, duration=0.1)
    assert compiled_ready(1, "rk4")
    s = Sampling(method="tsit5")
    simulate(RobotParams(), [0.01, 0, 0, 0, 0, 0], gains=gains, duration=0.1, sampling=s)
    assert compiled_ready(1, "tsit5")
    assert jit.is_cached(tsit5.run_serial)
