"""The batch service (equilibrist.runner): chunked, resumable, optionally distributed
evaluation - the same labels as one direct simulation, resumed bit for bit, chunks read
back checked, Dask runs equal to single-process runs, failures in one line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from equilibrist import ParameterError, RobotParams
from equilibrist.design.paper import paper_slow_gains
from equilibrist.runner import RunConfig, evaluate
from equilibrist.sim import Sampling, simulate

from .conftest import hang_guard

P = RobotParams()
CFG = RunConfig(
    params=P, gains=tuple(paper_slow_gains()), duration=4.0, sampling=Sampling(dt=2e-3, rate=250.0)
)


def _states(n, seed=0):
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 6))
    x[:, 0] = rng.uniform(-0.006, 0.006, n)
    x[:, 1] = rng.uniform(-0.1, 0.1, n)
    return x


def test_evaluate_equals_direct_simulation():
    X = _states(60)
    labels = evaluate(CFG, X, chunk_size=17, progress=False)
    direct = simulate(P, X, **CFG.simulate_kwargs()).outcome
    np.testing.assert_array_equal(labels, direct)
    assert len(set(labels.tolist())) >= 2  # the sample mixes outcomes


def test_interrupt_and_resume_gives_the_same_result(tmp_path):
    X = _states(90, seed=3)
    full = evaluate(CFG, X, chunk_size=10, progress=False)

    class Stop(Exception):
        pass

    def stop_after_third(ci):
        if ci == 2:
            raise Stop

    out = tmp_path / "chunks"
    with pytest.raises(Stop):
        evaluate(CFG, X, chunk_size=10, out_dir=out, progress=False, on_chunk=stop_after_third)
    (run,) = out.iterdir()  # one sub-folder per run, named by its fingerprint
    assert len(run.name) == 12 and (run / "manifest.json").is_file()
    assert len(list(run.glob("chunk-*.npy"))) == 3
    assert not list(out.rglob(".*tmp*"))  # nothing half-written
    seen = []
    resumed = evaluate(CFG, X, chunk_size=10, out_dir=out, progress=False, on_chunk=seen.append)
    assert seen == list(range(3, 9))  # only the missing chunks ran
    np.testing.assert_array_equal(resumed, full)
    # a third call computes nothing
    seen.clear()
    again = evaluate(CFG, X, chunk_size=10, out_dir=out, progress=False, on_chunk=seen.append)
    assert seen == [] and np.array_equal(again, full)


def test_runs_with_other_options_share_one_folder(tmp_path):
    X = _states(20)
    seen: list[int] = []
    a = evaluate(CFG, X, chunk_size=10, out_dir=tmp_path, progress=False)
    b = evaluate(CFG, X * 1.01, chunk_size=10, out_dir=tmp_path, progress=False)
    assert len(list(tmp_path.iterdir())) == 2  # two runs side by side
    # each resumes from its own chunks (nothing recomputed)
    again_a = evaluate(
        CFG, X, chunk_size=10, out_dir=tmp_path, progress=False, on_chunk=seen.append
    )
    again_b = evaluate(
        CFG, X * 1.01, chunk_size=10, out_dir=tmp_path, progress=False, on_chunk=seen.append
    )
    assert seen == [] and np.array_equal(a, again_a) and np.array_equal(b, again_b)


def test_chunk_folder_with_a_foreign_manifest_is_left_alone(tmp_path):
    # two fingerprints sharing 12 hex digits: the second run uses its full fingerprint
    X = _states(20)
    ref = evaluate(CFG, X, chunk_size=10, out_dir=tmp_path, progress=False)
    (run,) = tmp_path.iterdir()
    foreign = '{"fingerprint": "' + run.name + 'ffff"}'
    (run / "manifest.json").write_text(foreign)
    again = evaluate(CFG, X, chunk_size=10, out_dir=tmp_path, progress=False)
    np.testing.assert_array_equal(again, ref)
    assert (run / "manifest.json").read_text() == foreign
    assert sorted(len(p.name) for p in tmp_path.iterdir()) == [12, 64]


# ------------------------------------- a chunk read back, a short write, a lost cluster
def test_a_truncated_or_wrong_chunk_is_named_and_computed_again(tmp_path):
    from equilibrist.errors import EquilibristWarning

    X = _states(30)
    ref = evaluate(CFG, X, chunk_size=10, out_dir=tmp_path, progress=False)
    (run,) = tmp_path.iterdir()
    good = (run / "chunk-000002.npy").stat().st_mtime_ns
    data = (run / "chunk-000000.npy").read_bytes()
    (run / "chunk-000000.npy").write_bytes(data[: len(data) // 2])  # a disk-full leftover
    np.save(run / "chunk-000001.npy", np.zeros(3, dtype=np.int8))  # the wrong length
    (run / "manifest.json").write_text("")  # an empty manifest is written again
    with pytest.warns(EquilibristWarning) as seen:
        again = evaluate(CFG, X, chunk_size=10, out_dir=tmp_path, progress=False)
    np.testing.assert_array_equal(again, ref)
    text = " ".join(str(w.message) for w in seen)
    assert "chunk-000000.npy unreadable" in text and "chunk-000001.npy holds int8[3]" in text
    # with the manifest its checksum went too: the valid-looking one is not trusted
    # (issue 22 item 8) but computed again, with a notice, to the same labels
    assert "chunk-000002.npy has no checksum in the manifest" in text
    assert (run / "chunk-000002.npy").stat().st_mtime_ns >= good
    assert json.loads((run / "manifest.json").read_text())["n"] == 30


def test_a_short_chunk_write_fails_the_run_and_the_resume_completes(tmp_path, monkeypatch):
    import os

    from equilibrist.errors import OutputError

    X = _states(30)
    ref = evaluate(CFG, X, chunk_size=10, progress=False)
    real = os.fstat
    calls = []

    class Short:
        def __init__(self, st):
            self._st = st

        def __getattr__(self, name):
            return 100 if name == "st_size" else getattr(self._st, name)

    def fstat(fd):
        calls.append(fd)
        # the manifest, chunk 0, the manifest with its checksum, chunk 1
        return Short(real(fd)) if len(calls) == 4 else real(fd)

    monkeypatch.setattr(os, "fstat", fstat)
    with pytest.raises(OutputError, match="bytes reached the disk"):
        evaluate(CFG, X, chunk_size=10, out_dir=tmp_path, progress=False)
    monkeypatch.setattr(os, "fstat", real)
    (run,) = tmp_path.iterdir()
    assert sorted(p.name for p in run.iterdir()) == ["chunk-000000.npy", "manifest.json"]
    np.testing.assert_array_equal(
        evaluate(CFG, X, chunk_size=10, out_dir=tmp_path, progress=False), ref
    )


def _silent_server():
    """A TCP server that accepts and never answers (an HTTP server, not Dask)."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    conns = []

    def serve():
        while True:
            try:
                conns.append(srv.accept()[0])
            except OSError:
                return

    threading.Thread(target=serve, daemon=True).start()
    return srv, conns


def test_a_live_port_that_is_not_dask_is_refused_in_time(tmp_path, monkeypatch):
    pytest.importorskip("distributed")

    from equilibrist import runner
    from equilibrist.errors import OutputError

    monkeypatch.setattr(runner, "SCHEDULER_TIMEOUT", 1.0)
    srv, _ = _silent_server()
    address = f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    # the message names the 1 s set above, so the run gave up on that timeout; the hang
    # guard (not a speed assertion) only stops a connection that would wait forever
    with hang_guard(300), pytest.raises(OutputError, match="no Dask scheduler answered within 1 s"):
        evaluate(CFG, _states(4), scheduler=address, out_dir=tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()  # nothing created for a run that never started
    srv.close()


@pytest.mark.parametrize(
    ("address", "fragment"),
    [
        ("tls://127.0.0.1:8786", "tls:// needs TLS certificates"),
        ("http://127.0.0.1:8786", "must be a Dask scheduler address like tcp://host:8786"),
        ("localhost", "must be a Dask scheduler address"),
        ("tcp://host:99999", "must be a Dask scheduler address"),
    ],
)
def test_scheduler_addresses_are_checked_first(address, fragment, tmp_path):
    with pytest.raises(ParameterError, match=fragment):
        evaluate(CFG, _states(4), scheduler=address, out_dir=tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()


def test_a_cluster_without_workers_and_a_lost_scheduler_end_with_one_line(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    from equilibrist import runner
    from equilibrist.errors import OutputError

    monkeypatch.setattr(runner, "NO_WORKER_LIMIT", 1.0)
    monkeypatch.setattr(runner, "WORKER_POLL", 0.3)
    with distributed.LocalCluster(
        n_workers=0, processes=False, protocol="tcp", dashboard_address=None
    ) as empty:
        with pytest.raises(OutputError, match="has had no workers for 1 s"):
            evaluate(CFG, _states(4), scheduler=empty.scheduler_address, progress=False)
    cluster = distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        dashboard_address=None,
    )

    def lose(ci):
        cluster.close()

    with pytest.raises(OutputError, match=r"lost the Dask scheduler.*finished chunks are kept"):
        evaluate(
            CFG,
            _states(40),
            chunk_size=4,
            scheduler=cluster.scheduler_address,
            out_dir=tmp_path,
            progress=False,
            on_chunk=lose,
        )
    (run,) = tmp_path.iterdir()
    assert len(list(run.glob("chunk-*.npy"))) >= 1  # the chunk that arrived is kept


class _Stop(Exception):
    pass


@pytest.mark.parametrize(
    "error",
    [
        RuntimeError("Nanny failed to start."),  # what distributed's Server.start raises
        TimeoutError("Nanny start timed out after 60s."),
        OSError(98, "Address already in use"),
    ],
)
def test_a_local_cluster_that_cannot_start_ends_with_one_line(tmp_path, monkeypatch, error):
    # a loaded machine where dask's nanny does not come up: the same exception class
    # from the constructor, no real cluster; the chunks finished before are kept and the
    # run resumes from them
    pytest.importorskip("distributed")
    import dask.distributed

    from equilibrist.errors import OutputError

    X = _states(12)

    def stop(ci):
        raise _Stop

    with pytest.raises(_Stop):
        evaluate(CFG, X, chunk_size=4, out_dir=tmp_path, progress=False, on_chunk=stop)
    (run,) = tmp_path.iterdir()
    assert len(list(run.glob("chunk-*.npy"))) == 1

    def refuse(*args, **kwargs):
        raise error

    monkeypatch.setattr(dask.distributed, "LocalCluster", refuse)
    with pytest.raises(OutputError) as info:
        evaluate(CFG, X, chunk_size=4, out_dir=tmp_path, workers=2, progress=False)
    line = str(info.value)
    assert "\n" not in line
    assert line.startswith("`--workers` = 2: the local Dask cluster of 2 worker processes")
    assert f"({type(error).__name__}: " in line and "finished chunks are kept" in line
    assert len(list(run.glob("chunk-*.npy"))) == 1  # kept
    resumed = []
    labels = evaluate(
        CFG, X, chunk_size=4, out_dir=tmp_path, progress=False, on_chunk=resumed.append
    )
    assert resumed == [1, 2]  # the kept chunk is not run again
    np.testing.assert_array_equal(labels, evaluate(CFG, X, progress=False))


def test_robust_workers_whose_cluster_cannot_start_exit_2(tmp_path, monkeypatch, capsys):
    pytest.importorskip("distributed")
    import dask.distributed

    from .conftest import one_line_error, run_cli

    def refuse(*args, **kwargs):
        raise RuntimeError("Nanny failed to start.")

    monkeypatch.setattr(dask.distributed, "LocalCluster", refuse)
    argv = ["robust", "--controllers", "lqr", "--n", "4", "--sweep", "0", "--duration", "2"]
    with hang_guard(300):
        one_line_error(
            *run_cli(capsys, *argv, "--workers", "2", "--no-progress", "--out", tmp_path / "o"),
            "`--workers` = 2",
            "could not start (RuntimeError: Nanny failed to start.)",
        )
    assert not (tmp_path / "o").exists()  # nothing had finished: nothing left behind


def test_manifest_is_written_atomically_with_the_fingerprint(tmp_path):
    X = _states(20)
    evaluate(CFG, X, chunk_size=10, out_dir=tmp_path, progress=False)
    (run,) = tmp_path.iterdir()
    meta = json.loads((run / "manifest.json").read_text())
    assert meta["fingerprint"].startswith(run.name) and len(meta["fingerprint"]) == 64
    assert meta["n"] == 20 and meta["chunk_size"] == 10
    assert sorted(p.name for p in run.iterdir()) == [
        "chunk-000000.npy",
        "chunk-000001.npy",
        "manifest.json",
    ]


def test_chunks_depend_on_the_work_only(tmp_path, monkeypatch):
    # the chunking (and so the chunk folder) once depended on
    # os.cpu_count() and on Dask, so a run resumed elsewhere recomputed everything
    from equilibrist.runner import CHUNK_STEPS, chunk_size_for

    assert chunk_size_for(CFG) == CHUNK_STEPS // CFG.steps  # 2000 steps: 10000 per chunk
    X = _states(30)
    evaluate(CFG, X, chunk_size=10, out_dir=tmp_path, progress=False)
    first = sorted(tmp_path.iterdir())
    monkeypatch.setattr("os.cpu_count", lambda: 64)
    evaluate(CFG, X, out_dir=tmp_path / "b", progress=False)
    evaluate(CFG, X, out_dir=tmp_path / "b", progress=False)
    assert (
        len(list((tmp_path / "b").iterdir())) == 1 and sorted(tmp_path.iterdir())[:1] == first[:1]
    )


def test_dask_local_cluster_equals_single_process(tmp_path):
    pytest.importorskip("distributed")
    X = _states(40, seed=7)
    single = evaluate(CFG, X, chunk_size=8, progress=False)
    dist = evaluate(CFG, X, chunk_size=8, workers=2, progress=False, out_dir=tmp_path / "c")
    np.testing.assert_array_equal(dist, single)
    assert len(list((tmp_path / "c").glob("*/chunk-*.npy"))) == 5


# ---------------------------------------------------------------- an interrupted run
@pytest.mark.slow
def test_ctrl_c_says_what_was_kept_and_resumes(tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    argv = [sys.executable, "-m", "equilibrist", "region", "slice"]
    argv += ["--x", "alpha:-0.01:0.01:120", "--y", "beta:-0.2:0.2:120", "--duration", "60"]
    argv += ["--out", str(tmp_path), "--no-progress"]
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    # hang guard, not a speed assertion: wait for the first chunk as long as a loaded
    # machine may need (the run itself is 60 s x 14400 trajectories, far longer)
    deadline = time.monotonic() + 600
    while not list(tmp_path.glob("chunks/*/chunk-*.npy")) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("equilibrist: interrupted; the finished work in")
    assert "run the same command again to resume" in last
    assert list(tmp_path.glob("chunks/*/chunk-*.npy"))  # kept
