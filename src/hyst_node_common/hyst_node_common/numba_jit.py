"""
The numba binding of the compiled kernels: options, the C math library, the cache guard.

Shared by :mod:`hyst_sim.models`, :mod:`hyst_sim.plant`, :mod:`adaptive_ctrl.laws` and
:mod:`hyst_lab.offline.fastsim`, so that all of them compile with the same options and call
the same C functions:

- :func:`kernel` compiles a function with :data:`KERNEL_OPTIONS` (nopython, cached on disk,
  IEEE float semantics, never ``fastmath``, no reference counting);
- :data:`c_sin`, :data:`c_exp`, :data:`c_pow` are the C library's functions, called directly
  from compiled code (:func:`_bind_libm`): the same floats as CPython's ``math`` module and
  numpy's scalar power, the readable oracle;
- :func:`guard_cache` drops a module's cached kernels when a file they were compiled from,
  other than their own, has changed (numba checks only the function's own file).

No ROS.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
import ctypes
import ctypes.util
import hashlib
import math
from pathlib import Path
from types import ModuleType
from typing import Any, cast, TypeVar

from llvmlite import binding as llvm_binding  # type: ignore[import-untyped]
import numba

_F = TypeVar('_F', bound=Callable[..., Any])
# numba options of every kernel (see :func:`kernel`); ``_nrt`` is not in numba's stubs.
KERNEL_OPTIONS: dict[str, Any] = {
    'cache': True,
    'nogil': True,
    'error_model': 'numpy',
    'fastmath': False,
    '_nrt': False,
}
# The same for an ``overload`` or an uncached copy: compiled into callers whose caches are
# guarded, so not cached itself.
UNCACHED_OPTIONS: dict[str, Any] = {k: v for k, v in KERNEL_OPTIONS.items() if k != 'cache'}


def kernel(fn: _F) -> _F:
    """
    Compile ``fn`` with numba: nopython, cached on disk, IEEE (numpy) float semantics.

    Never ``fastmath``. Without reference counting (``_nrt=False``): the kernels allocate
    nothing and only borrow the caller's arrays, and the atomic reference-count updates of
    every array argument would otherwise cost about a fifth of a closed-loop step.
    """
    return cast(_F, numba.njit(**KERNEL_OPTIONS)(fn))


def inline_kernel(fn: _F) -> _F:
    """Compile ``fn`` as :func:`kernel`, inlined into its callers by numba."""
    return cast(_F, numba.njit(inline='always', **KERNEL_OPTIONS)(fn))


def entry_point(fn: Callable[..., Any], *args: Any) -> Callable[..., Any]:
    """
    Return the compiled code of the kernel ``fn`` for the types of ``args``, to call directly.

    A kernel called through its dispatcher works out the numba type of every argument on each
    call, which for named tuples of arrays costs several microseconds; the entry point of one
    signature skips that. Its caller must pass arguments of exactly these types (the same
    named tuples, C-contiguous float64 arrays). With numba's JIT disabled: ``fn`` itself.
    """
    if numba.config.DISABLE_JIT:  # type: ignore[attr-defined]
        return fn
    signature = tuple(numba.typeof(a) for a in args)
    dispatcher = cast(Any, fn)
    dispatcher.compile(signature)
    return cast(Callable[..., Any], dispatcher.overloads[signature].entry_point)


def _bind_libm(name: str, nargs: int, fallback: Callable[..., float]) -> Callable[..., float]:
    """
    Return the C library's ``name`` as a function compiled code calls directly.

    numba routes ``math.sin``, ``math.exp`` and ``**`` through wrappers of its own helper
    library, which bind the oldest glibc symbol versions (``exp@GLIBC_2.2.5`` and
    ``pow@GLIBC_2.2.5`` still go through the SVID error wrapper). The same C functions,
    called directly, return the same floats as CPython's ``math`` module and numpy's scalar
    power (the oracle) and save those hops, a few percent of a step. The binding is a named
    symbol (``hyst_libm_<name>``) so that cached kernels stay valid in every process; without
    a C math library (not glibc), or with numba's JIT disabled, ``fallback`` (``math.<name>``)
    is used.
    """
    if numba.config.DISABLE_JIT:  # type: ignore[attr-defined]  # the kernels run as Python
        return fallback
    path = ctypes.util.find_library('m')
    try:
        lib = ctypes.CDLL(path)
        address = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
    except (OSError, AttributeError, TypeError):
        return fallback
    if not address:
        return fallback
    symbol = f'hyst_libm_{name}'
    llvm_binding.add_symbol(symbol, address)
    sig = numba.float64(*([numba.float64] * nargs))
    return cast(Callable[..., float], numba.types.ExternalFunction(symbol, sig))


# The C functions the kernels call (same floats as CPython's math module).
c_sin = _bind_libm('sin', 1, math.sin)
c_exp = _bind_libm('exp', 1, math.exp)
c_pow = _bind_libm('pow', 2, math.pow)


def guard_cache(module: ModuleType, sources: Iterable[ModuleType]) -> None:
    """
    Drop the cached kernels defined in ``module`` if a file of ``sources`` has changed.

    numba invalidates a cached function only when its own file changes, but a kernel is
    compiled with everything it calls or reads: constants and kernels of other modules (this
    one's options and C functions among them). A fingerprint of the ``sources`` files is kept
    next to each cached kernel of ``module`` (``<module>.<kernel>.deps``); on a mismatch the
    kernel's cache index is flushed, so it compiles again. Call it at the end of ``module``,
    before any of its kernels runs. Where the cache cannot be written, caching is disabled.
    """
    digest = hashlib.sha256()
    for mod in sources:
        digest.update(Path(cast(str, mod.__file__)).read_bytes())
    stamp = digest.hexdigest()
    short = module.__name__.rsplit('.', 1)[-1]
    for name, fn in sorted(vars(module).items()):
        py_func = getattr(fn, 'py_func', None)
        cache = getattr(fn, '_cache', None)
        path = getattr(cache, 'cache_path', None)
        if py_func is None or cache is None or py_func.__module__ != module.__name__ or not path:
            continue
        stamp_file = Path(path) / f'{short}.{name}.deps'
        try:
            if stamp_file.is_file() and stamp_file.read_text() == stamp:
                continue
            cache.flush()
            stamp_file.write_text(stamp)
        except OSError:
            cache.disable()
