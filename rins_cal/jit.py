"""numba for the kernels of rins_cal and alignment, with what its first compile looks for.

Every module with compiled kernels imports numba from here (``from rins_cal.jit import numba``).
The first compile or cache load of a process refreshes numba's target registries, which imports
``numba.np.arraymath``; that module's import checks for BLAS with
``import scipy.linalg.cython_blas``, and importing that runs ``scipy.linalg``'s package
``__init__`` first: about 0.4 s of a fresh ``rins-cal navigate`` (issue 13), for a command that
never calls scipy.linalg. :func:`preload_blas` loads the two extension modules numba reads,
``cython_blas`` and ``cython_lapack`` (their own initialisation imports nothing of
scipy.linalg), under the names numba imports them by, before numba's first compile; numba's
``import`` then finds them in ``sys.modules``, and its BLAS and LAPACK calls take their
function pointers from them as before (the same modules, the same library: scipy's
OpenBLAS). A later ``import scipy.linalg`` runs its package ``__init__`` as usual, and a
one-time finder (:class:`_BindOnImport`) then binds the same module objects as its attributes,
as the import system would have.

Nothing is done where scipy.linalg is imported already, where numba has compiled before, or
where anything is not as expected (no scipy, other file names): numba then imports scipy.linalg
itself, exactly as without this module.

**Cached kernels loaded without the registries** (:func:`light_cache_loads`). numba's cache
load begins with a full refresh of the target context (``Cache.load_overload``): it imports
and installs every typing and lowering registry (``numba.cpython.*``, ``numba.np.*``,
``numba.typed``, ...), 0.3-0.4 s of every fresh command, although loading a compiled library
needs none of them, only the symbols the object code links against. Those come from the NRT
(``rtsys.initialize``, the refresh's first step), numba's C helpers and C math functions (at
the target context's creation) and the hash secret (``numba.cpython.hashing``, at its
import); parallel kernels' (none here) from their own initialisation. The light load makes
exactly those ready, then loads the cached library; a compile (a kernel not in the cache, or
a new type signature) still refreshes everything first (numba's compiler does, whatever the
cache did). Only for the numba versions of :data:`LIGHT_LOAD_VERSIONS` (the symbol sources
checked against their sources) and the CPU target; ``RINS_CAL_NUMBA_LIGHT_LOAD=0`` turns it off.
"""
from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys

__all__ = ["numba", "preload_blas", "light_cache_loads", "LIGHT_LOAD_VERSIONS"]

#: numba versions whose cache load :func:`light_cache_loads` makes lighter: the sources of the
#: symbols their compiled code links against were read for these (``ll.add_symbol`` callers)
LIGHT_LOAD_VERSIONS = ("0.68.",)

#: the scipy extension modules numba imports at its first compile (BLAS) or at its first
#: linear-algebra function (LAPACK)
BLAS_MODULES = ("cython_blas", "cython_lapack")


def preload_blas() -> bool:
    """Load scipy.linalg's ``cython_blas`` and ``cython_lapack`` without the package's
    ``__init__`` (module docstring). Returns True if they are now loaded by this call."""
    if "scipy.linalg" in sys.modules or any(f"scipy.linalg.{m}" in sys.modules for m in BLAS_MODULES):
        return False
    if "numba.np.arraymath" in sys.modules:          # numba has compiled: it has looked already
        return False
    try:
        spec = importlib.util.find_spec("scipy")
    except (ImportError, ValueError):
        return False
    if spec is None or not spec.submodule_search_locations:
        return False
    where = [f"{p}/linalg" for p in spec.submodule_search_locations]
    specs = []
    for name in BLAS_MODULES:
        full = f"scipy.linalg.{name}"
        s = importlib.machinery.PathFinder.find_spec(full, where)
        if s is None or not isinstance(s.loader, importlib.machinery.ExtensionFileLoader):
            return False
        specs.append((full, s))
    loaded = []
    try:
        for full, s in specs:
            mod = importlib.util.module_from_spec(s)
            sys.modules[full] = mod
            loaded.append(full)
            s.loader.exec_module(mod)
    except Exception:
        for full in loaded:                  # as if never tried: numba's own import then runs
            sys.modules.pop(full, None)
        return False
    sys.meta_path.insert(0, _BindOnImport())
    return True


class _BindOnImport(importlib.abc.MetaPathFinder):
    """Once, at a later ``import scipy.linalg``: the package found as usual, and after its
    ``__init__`` the preloaded modules bound as its attributes (``scipy.linalg.cython_blas``),
    which the import system does for a submodule imported after its package."""

    def find_spec(self, fullname, path, target=None):
        if fullname != "scipy.linalg":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path, target)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run = spec.loader.exec_module

        def exec_module(module):
            run(module)
            for name in BLAS_MODULES:
                sub = sys.modules.get(f"scipy.linalg.{name}")
                if sub is not None:
                    setattr(module, name, sub)

        spec.loader.exec_module = exec_module
        return spec


def light_cache_loads() -> bool:
    """Make numba load cached CPU kernels without refreshing its registries (module docstring).
    Returns True if installed by this call."""
    if os.environ.get("RINS_CAL_NUMBA_LIGHT_LOAD", "1").strip() == "0":
        return False
    if not numba.__version__.startswith(LIGHT_LOAD_VERSIONS):
        return False
    try:
        from numba.core import caching
        from numba.core.cpu import CPUContext
        from numba.core.runtime import rtsys
    except ImportError:
        return False
    full = caching.Cache.load_overload
    if getattr(full, "light", False):
        return False
    ready = set()

    def load_overload(self, sig, target_context):
        if type(target_context) is not CPUContext:
            return full(self, sig, target_context)
        if id(target_context) not in ready:
            try:
                rtsys.initialize(target_context)          # the NRT's symbols (refresh's first step)
                import numba.cpython.hashing  # noqa: F401  (the hash secret's symbols, at its import)
            except Exception:
                return full(self, sig, target_context)
            ready.add(id(target_context))
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    load_overload.light = True
    load_overload.__doc__ = full.__doc__
    caching.Cache.load_overload = load_overload
    return True


preload_blas()

import numba  # noqa: E402  (after the preload, which must come before numba's first compile)

light_cache_loads()
