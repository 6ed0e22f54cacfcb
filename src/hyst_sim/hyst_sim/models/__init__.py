"""
The compiled plant models, each written once, and the one registry of them.

A model module (:mod:`~hyst_sim.models.arm` for both arms, :mod:`~hyst_sim.models.
integrator_chain`) defines ``Params`` (a named tuple), ``make_params(model)`` from the
readable model of :mod:`hyst_sim.plants` and a kernel ``integrate(p, x, u, t, dt, substeps,
work, tab, to) -> status`` that advances the state ``x`` in place over one control period with
the plant input ``u`` held. :func:`model_integrate` calls the ``integrate`` of the module whose
``Params`` it is given, bound when numba compiles the caller (:mod:`hyst_sim.plant`, the batch
engine), which so caches once per model.
"""

from __future__ import annotations

import sys
from types import ModuleType
from typing import Any

from numba.extending import overload

from hyst_node_common import numba_jit
from hyst_node_common.numba_jit import UNCACHED_OPTIONS
from hyst_sim.models import arm, common, integrator_chain
from hyst_sim.plants import ArmWithMotor, IntegratorChain, PlantModel, SingleLinkArm

MODELS: dict[type, ModuleType] = {
    SingleLinkArm: arm,
    ArmWithMotor: arm,
    IntegratorChain: integrator_chain,
}


def model_module(model: PlantModel) -> ModuleType:
    """Return the compiled module of a readable model (ValueError: none for its type)."""
    for cls, module in MODELS.items():
        if isinstance(model, cls):
            return module
    raise ValueError(f'no compiled kernel for plant model {type(model).__name__}')


def model_integrate(
    p: Any, x: Any, u: float, t: float, dt: float, substeps: int, work: Any, tab: Any, to: int
) -> int:
    """Call the ``integrate`` of the model of ``p`` (in Python; compiled code binds it)."""
    status: int = sys.modules[type(p).__module__].integrate(
        p, x, u, t, dt, substeps, work, tab, to
    )
    return status


@overload(model_integrate, jit_options=UNCACHED_OPTIONS, inline='always')  # type: ignore[arg-type]
def _model_integrate_compiled(
    p: Any, x: Any, u: Any, t: Any, dt: Any, substeps: Any, work: Any, tab: Any, to: Any
) -> Any:
    # Binds the ``integrate`` of the model whose ``Params`` type ``p`` has.
    integrate = sys.modules[p.instance_class.__module__].integrate

    def call(
        p: Any, x: Any, u: Any, t: Any, dt: Any, substeps: Any, work: Any, tab: Any, to: Any
    ) -> Any:
        return integrate(p, x, u, t, dt, substeps, work, tab, to)

    return call


def kernel_sources() -> tuple[ModuleType, ...]:
    """Return the modules a compiled caller of the models is compiled from (its cache guard)."""
    modules = sorted(set(MODELS.values()), key=lambda m: m.__name__)
    return (numba_jit, common, sys.modules[__name__], *modules)
