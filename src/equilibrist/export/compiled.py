"""The exported C controller, compiled with the system C compiler and called from Python.

:class:`CompiledController` builds ``eq_controller.c`` (as :func:`~equilibrist.export.c.
c_sources` writes it) with a small batch entry point into a shared library and loads it
through :mod:`ctypes`.  It is a runtime controller of the sampled loop
(:func:`~equilibrist.sim.loop.simulate_loop`: ``reset(n, *, rng)``, ``__call__(t, y)``),
one C state per trajectory, so the very code a microcontroller runs closes the loop on
the simulated robot - the offline equivalent of ``equilibrist hil``.  The C state is
opaque here (``eq_controller_size()`` bytes each): the Python side never mirrors the
struct.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError

__all__ = ["CompiledController", "compiler"]

_BATCH_C = """\
/* eq_batch.c - n controllers stepped at once (equilibrist.export.compiled). */
#include "eq_controller.h"

void eq_reset_batch(unsigned char *states, int n);
void eq_step_batch(unsigned char *states, const eq_real *y, eq_real *u, int n);

void eq_reset_batch(unsigned char *states, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        eq_reset((eq_controller *)(void *)(states + (size_t)i * sizeof(eq_controller)));
    }
}

void eq_step_batch(unsigned char *states, const eq_real *y, eq_real *u, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        u[i] = eq_step((eq_controller *)(void *)(states + (size_t)i * sizeof(eq_controller)),
                       y + (size_t)i * EQ_N_Y);
    }
}
"""
FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")


def compiler() -> str | None:
    """The system C compiler (``cc``, else ``gcc``), or None."""
    return shutil.which("cc") or shutil.which("gcc")


class CompiledController:
    """The exported C controller in ``folder`` as a runtime controller of the loop.

    Parameters
    ----------
    folder
        Where ``eq_controller.h`` and ``eq_controller.c`` are.
    outputs
        The measurement columns the controller reads (its ``EQ_N_Y`` values).
    rate
        Its control rate, Hz (checked by the loop against the sampling).
    delay
        The samples of delay it models (checked by the loop).
    single
        Compile with ``-DEQ_SINGLE`` (single precision, as on a Cortex-M4F).

    Raises
    ------
    ParameterError
        If no C compiler is found or the code does not compile warning-free.
    """

    def __init__(
        self,
        folder: str | Path,
        *,
        outputs: tuple[str, ...],
        rate: float,
        delay: int = 0,
        single: bool = False,
    ) -> None:
        cc = compiler()
        if cc is None:
            raise ParameterError(
                "no C compiler (cc or gcc) to build the exported controller", field="cc"
            )
        src = Path(folder)
        self._tmp = tempfile.TemporaryDirectory(prefix="eq-compiled-")
        build = Path(self._tmp.name)
        for name in ("eq_controller.h", "eq_controller.c"):
            shutil.copyfile(src / name, build / name)
        (build / "eq_batch.c").write_text(_BATCH_C)
        lib = build / "libeq.so"
        cmd = [cc, *FLAGS, *(["-DEQ_SINGLE"] if single else []), "-shared", "-fPIC"]
        cmd += ["eq_controller.c", "eq_batch.c", "-o", str(lib), "-lm"]
        done = subprocess.run(cmd, cwd=build, capture_output=True, text=True)
        if done.returncode != 0:
            first = (done.stderr.strip().splitlines() or ["?"])[0]
            raise ParameterError(f"the exported controller does not compile: {first}", field="cc")
        self.lib = ctypes.CDLL(str(lib))
        self.real = ctypes.c_float if single else ctypes.c_double
        self.dtype = np.float32 if single else np.float64
        self.lib.eq_controller_size.restype = ctypes.c_size_t
        self.size = int(self.lib.eq_controller_size())
        self.outputs = tuple(outputs)
        self.period = 1.0 / rate
        self.delay = delay
        self.single = single
        self._states = ctypes.create_string_buffer(self.size)
        self._n = 1

    def reset(self, n: int, *, rng: np.random.Generator | None = None) -> None:
        """Fresh C states for ``n`` trajectories (``eq_reset`` each)."""
        self._n = int(n)
        self._states = ctypes.create_string_buffer(self.size * self._n)
        self.lib.eq_reset_batch(self._states, ctypes.c_int(self._n))

    def __call__(self, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """The voltages ``eq_step`` returns for the measurements ``y`` (n, EQ_N_Y)."""
        Y = np.ascontiguousarray(y, dtype=self.dtype)
        if Y.shape != (self._n, len(self.outputs)):
            raise ParameterError(
                f"`y` must have shape ({self._n}, {len(self.outputs)}): {Y.shape}", field="y"
            )
        U = np.empty(self._n, dtype=self.dtype)
        ptr = ctypes.POINTER(self.real)
        self.lib.eq_step_batch(
            self._states,
            Y.ctypes.data_as(ptr),
            U.ctypes.data_as(ptr),
            ctypes.c_int(self._n),
        )
        return U.astype(float)
