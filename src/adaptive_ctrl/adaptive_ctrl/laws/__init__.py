"""
The control laws: numba kernels over named tuples, one module each.

A law (:mod:`~adaptive_ctrl.laws.command_filter`, :mod:`~adaptive_ctrl.laws.dsc`,
:mod:`~adaptive_ctrl.laws.pid`, or a user's own: docs/extending.md) defines:

- ``FIELDS``: its diagnostic blocks (:class:`~adaptive_ctrl.laws.common.FieldBlock`), which
  begin with ``time_s``, ``zeta_d``, ``dzeta_d`` and include ``theta_hat`` and ``v``;
- ``Params``, ``State`` and ``Diagnostics``: named tuples, the last two of float arrays
  (``Diagnostics`` one per block of ``FIELDS``, in that order);
- ``make_params(cfg)`` (ValueError for bad values) and ``initial_state(n)``;
- ``step(p, s, nxt, x, zd, dzd, dt, d) -> (status, v)``, a kernel: one control period from the
  measured state ``x`` and the reference now ``(zd, dzd)``; it writes the next state to ``nxt``
  (complete on success) and the diagnostics to ``d``, and leaves ``s`` unchanged.

:func:`control_step` is the step every driver runs (:class:`adaptive_ctrl.controller.Controller`,
:mod:`hyst_lab.offline.fastsim`): it calls the ``step`` of the law whose ``Params`` type it is
compiled for, so that compiled drivers cache one loop per law.
"""

from __future__ import annotations

import importlib
import math
import sys
import types
from types import ModuleType
from typing import Any

import numba
from numba.extending import overload
import numpy as np
import numpy.typing as npt

from adaptive_ctrl import methods
from adaptive_ctrl.laws import common
from adaptive_ctrl.laws.common import BAD_INPUT, reference_eval, REQUIRED_FIELDS
from adaptive_ctrl.methods import method as method_record
from adaptive_ctrl.methods import METHODS
from hyst_node_common import numba_jit
from hyst_node_common.numba_jit import guard_cache, inline_kernel, UNCACHED_OPTIONS

FloatArray = npt.NDArray[np.float64]


def law_module(method: str) -> ModuleType:
    """
    Return the law module of the registry's ``method`` (imported on first use).

    :raises ValueError: for an unknown method, or a module that is not a law (naming what
        it lacks).
    """
    module = importlib.import_module(method_record(method).law)
    check_law(module)
    return module


def check_law(module: ModuleType) -> None:
    """Raise ValueError unless ``module`` defines what a law must (see the module doc)."""
    missing = [name for name in methods.LAW_NAMES if not hasattr(module, name)]
    if missing:
        raise ValueError(f'law module {module.__name__} lacks {", ".join(missing)}')
    blocks = tuple(b.name for b in module.FIELDS)
    if tuple(module.Diagnostics._fields) != blocks:
        raise ValueError(
            f'law module {module.__name__}: Diagnostics fields {module.Diagnostics._fields} '
            f'must be the FIELDS blocks {blocks}'
        )
    if blocks[:3] != ('time_s', 'zeta_d', 'dzeta_d') or not REQUIRED_FIELDS <= set(blocks):
        raise ValueError(
            f'law module {module.__name__}: FIELDS must begin with time_s, zeta_d, dzeta_d '
            f'and include {", ".join(sorted(REQUIRED_FIELDS))}'
        )


def law_step(p: Any, s: Any, nxt: Any, x: Any, zd: float, dzd: float, dt: float, d: Any) -> Any:
    """Call the ``step`` of the law of ``p`` (in Python; compiled code binds it statically)."""
    return sys.modules[type(p).__module__].step(p, s, nxt, x, zd, dzd, dt, d)


@overload(law_step, jit_options=UNCACHED_OPTIONS, inline='always')  # type: ignore[arg-type]
def _law_step_compiled(
    p: Any, s: Any, nxt: Any, x: Any, zd: Any, dzd: Any, dt: Any, d: Any
) -> Any:
    # Binds the ``step`` of the law whose ``Params`` type ``p`` has.
    law_kernel = sys.modules[p.instance_class.__module__].step

    def call(p: Any, s: Any, nxt: Any, x: Any, zd: Any, dzd: Any, dt: Any, d: Any) -> Any:
        return law_kernel(p, s, nxt, x, zd, dzd, dt, d)

    return call


@inline_kernel
def control_step(
    p: Any,
    ref: common.ReferenceParams,
    s: Any,
    nxt: Any,
    t: float,
    x: FloatArray,
    dt: float,
    d: Any,
    rtab: FloatArray,
    ro: int,
) -> tuple[int, float]:
    """
    One control step at ``t`` from the measured ``x``; return ``(status, v)``.

    The reference is ``rtab[ro:ro + 2]`` if ``rtab`` is not empty (a precomputed
    :func:`~adaptive_ctrl.laws.common.reference_table`), else evaluated now. On a status of
    at most ``LIMITED`` the caller takes ``nxt`` as the controller state.
    """
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return BAD_INPUT, 0.0
    if rtab.shape[0] > 0:
        zd = rtab[ro]
        dzd = rtab[ro + 1]
    else:
        zd, dzd = reference_eval(ref, t)
    d.time_s[0] = t
    d.zeta_d[0] = zd
    d.dzeta_d[0] = dzd
    status, v = law_step(p, s, nxt, x, zd, dzd, dt, d)
    return status, v


def is_builtin(law: ModuleType) -> bool:
    """Return whether ``law`` is one of this package's laws (else a user's, from outside)."""
    return law.__name__.startswith(__name__ + '.')


def uncached(fn: Any, **bindings: Any) -> Any:
    """
    Return a copy of the kernel ``fn`` compiled without the on-disk cache.

    ``bindings`` replace globals it calls (their uncached copies). A law from outside this
    package runs through such copies: its types never enter the caches of the project's
    drivers, whose index every process reads (a type there that a process cannot import
    would break it).
    """
    py_func = getattr(fn, 'py_func', None)
    if py_func is None:  # numba's JIT is disabled: the kernels are Python functions
        return fn
    copy = types.FunctionType(
        py_func.__code__, {**py_func.__globals__, **bindings}, py_func.__name__,
        py_func.__defaults__, py_func.__closure__,
    )  # fmt: skip
    return numba.njit(**UNCACHED_OPTIONS)(copy)


control_step_uncached = uncached(control_step)
flatten_uncached = uncached(common.flatten)


def drivers(law: ModuleType) -> tuple[Any, Any]:
    """Return the ``(control_step, flatten)`` kernels ``law`` runs through (see uncached)."""
    if is_builtin(law):
        return control_step, common.flatten
    return control_step_uncached, flatten_uncached


def kernel_sources() -> tuple[ModuleType, ...]:
    """Return the modules the cached drivers of the laws are compiled from (their guard)."""
    prefix = __name__ + '.'
    laws = tuple(law_module(m.name) for m in METHODS if m.law.startswith(prefix))
    return (numba_jit, methods, common, sys.modules[__name__], *laws)


# Last, once every kernel is defined: control_step is compiled with every law it binds.
guard_cache(sys.modules[__name__], kernel_sources())
