"""How the compiled core is compiled and cached: one decorator, :func:`kernel_jit`, and a
numba disk cache whose key follows every file of the kernel.

numba keeps a compiled function in an index file named after the function (module,
qualified name, line) whose *source stamp* is a hash of the file that defines the
function; a stale stamp makes it recompile.  A function's compiled code also contains
the code of every jitted function it calls and the values of the globals it reads
(numba freezes them), so an edit of ``physics.py`` changes the RK4 worker of ``rk4.py``
without changing ``rk4.py``: numba's own stamp would load the stale worker.  The kernel's
functions are therefore cached with locators whose stamp is numba's stamp of the file
*and* :data:`SOURCE_KEY`, a hash of every source file of this package and of the values
it freezes from elsewhere (outcome codes, record columns); editing any of them
invalidates every cached kernel function (``tests/test_kernel_cache.py`` checks the
mechanism).  The cache folders themselves are numba's (``NUMBA_CACHE_DIR``, else
``__pycache__`` beside the file, else the user's cache folder); with none writable, a
private temporary folder (one warning), or no cache at all.
"""

from __future__ import annotations

import hashlib
import tempfile
import warnings
from pathlib import Path
from typing import ClassVar

from numba import njit
from numba.core.caching import (
    CompileResultCacheImpl,
    FunctionCache,
    InTreeCacheLocator,
    UserProvidedCacheLocator,
    UserWideCacheLocator,
)

from ..results import RECORD_COLUMNS, Outcome

#: numba options of every kernel function: IEEE arithmetic (no fast-math, so the same
#: operations give the same bits in every path), numpy's error model (no exception
#: checks on division).
JIT_OPTIONS = {"fastmath": False, "error_model": "numpy"}


def _source_files() -> list[Path]:
    return sorted(Path(__file__).resolve().parent.glob("*.py"))


def source_key(files: list[Path] | None = None) -> str:
    """SHA-256 of the kernel's source files and of the values it takes from elsewhere
    (the outcome codes and record columns of :mod:`..results`)."""
    h = hashlib.sha256(repr(([(m.name, int(m)) for m in Outcome], RECORD_COLUMNS)).encode())
    for path in _source_files() if files is None else files:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


#: Part of the stamp of every cached kernel function (see the module docstring).
SOURCE_KEY = source_key()


class _KeyedStamp:
    """Locator mixin: numba's stamp of the defining file, and :data:`SOURCE_KEY`."""

    def get_source_stamp(self):
        return (super().get_source_stamp(), SOURCE_KEY)


class _UserProvided(_KeyedStamp, UserProvidedCacheLocator):
    pass


class _InTree(_KeyedStamp, InTreeCacheLocator):
    pass


class _UserWide(_KeyedStamp, UserWideCacheLocator):
    pass


_WARNED = []


def _warn_once(where: str) -> None:
    """One warning a process that numba cannot cache where it usually does."""
    if _WARNED:
        return
    _WARNED.append(where)
    from ...errors import EquilibristWarning

    warnings.warn(
        f"numba cannot cache beside the package or in the home folder; {where}",
        EquilibristWarning,
        stacklevel=5,
    )


class _Temporary(_KeyedStamp, UserProvidedCacheLocator):
    """Last resort: a private temporary folder (nothing else is writable)."""

    folder: str | None = None

    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        if _Temporary.folder is None:
            _Temporary.folder = tempfile.mkdtemp(prefix="equilibrist-numba-")
        self._cache_path = str(Path(_Temporary.folder) / self.get_suitable_cache_subpath(py_file))

    @classmethod
    def from_function(cls, py_func, py_file):
        self = super(UserProvidedCacheLocator, cls).from_function(py_func, py_file)
        if self is not None:
            _warn_once(
                f"caching the simulation core in the temporary folder {cls.folder} (set "
                "NUMBA_CACHE_DIR to keep it)"
            )
        return self


class _KernelCacheImpl(CompileResultCacheImpl):
    _locator_classes: ClassVar[list] = [_UserProvided, _InTree, _UserWide, _Temporary]


class KernelCache(FunctionCache):
    """numba's function cache with the kernel's locators."""

    _impl_class = _KernelCacheImpl


def kernel_jit(*, parallel: bool = False, inline: str = "never"):
    """``numba.njit`` with :data:`JIT_OPTIONS` and the kernel's disk cache."""

    def decorate(fn):
        dispatcher = njit(parallel=parallel, inline=inline, **JIT_OPTIONS)(fn)
        try:
            dispatcher._cache = KernelCache(fn)  # what njit(cache=True) does, keyed
        except RuntimeError:  # no folder at all
            _warn_once("caching nowhere: the simulation core is compiled in every process")
        return dispatcher

    return decorate


def is_cached(dispatcher) -> bool:
    """Whether ``dispatcher`` is compiled in this process or has a fresh disk cache entry
    (index present, stamp current, at least one compiled signature)."""
    if dispatcher.signatures:
        return True
    cache = getattr(dispatcher, "_cache", None)
    if not isinstance(cache, KernelCache):
        return False  # no disk cache: the first call compiles
    return bool(cache._cache_file._load_index())
