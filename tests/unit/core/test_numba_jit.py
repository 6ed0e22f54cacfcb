"""
The shared numba binding (hyst_node_common.numba_jit) and the layouts the kernels derive.

``guard_cache``: numba re-validates a cached kernel only against its own file; a constant of
another module is compiled into it. The test runs a cached kernel that reads a constant of a
second module, changes that module, and runs it again in a new process: without the guard
the stale constant comes back from the cache (numba's behaviour the guard exists for), with
it the kernel compiles again.
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import numpy as np
from oracle.controllers import FIELD_LAYOUTS, field_names
import pytest

from adaptive_ctrl import laws
from adaptive_ctrl.controller import method_fields
from adaptive_ctrl.laws import law_module
from adaptive_ctrl.laws.common import new_diagnostics
from hyst_lab.offline.params import load_run_config
from hyst_node_common import numba_jit
from hyst_sim import models as hyst_models
from hyst_sim import plant as hyst_plant
from hyst_sim.models import backlash as hysteresis
from hyst_sim.models import MODELS
from hyst_sim.plant import Plant, plant_params
from hyst_sim.plants import LinearActuator

REPO = Path(__file__).resolve().parents[3]

KERNEL_MODULE = """
import sys
import dep
from hyst_node_common.numba_jit import guard_cache, kernel

@kernel
def shifted(x: float) -> float:
    return x + dep.SHIFT

if {guard}:
    guard_cache(sys.modules[__name__], (dep,))
"""


def _run_kernel(folder: Path) -> float:
    """Return ``shifted(0.0)`` of the module in ``folder``, run in a fresh interpreter."""
    src = [str(REPO / 'src' / p) for p in ('hyst_node_common',)]
    code = 'import kern; print(kern.shifted(0.0))'
    out = subprocess.run(
        [sys.executable, '-c', code],
        cwd=folder,
        # No bytecode: dep.py is rewritten with a file of the same size, maybe within the same
        # second, and a .pyc is taken as current by its source's mtime (in seconds) and size.
        env={
            'PYTHONPATH': ':'.join([str(folder), *src]),
            'PATH': '/usr/bin:/bin',
            'PYTHONDONTWRITEBYTECODE': '1',
        },
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return float(out.stdout)


@pytest.mark.parametrize('guard', [False, True])
def test_guard_cache_drops_kernels_compiled_with_a_changed_module(
    tmp_path: Path, guard: bool
) -> None:
    (tmp_path / 'kern.py').write_text(KERNEL_MODULE.format(guard=guard))
    (tmp_path / 'dep.py').write_text('SHIFT = 1.0\n')
    assert _run_kernel(tmp_path) == 1.0
    (tmp_path / 'dep.py').write_text('SHIFT = 2.0\n')
    assert _run_kernel(tmp_path) == (2.0 if guard else 1.0)
    assert _run_kernel(tmp_path) == (2.0 if guard else 1.0)


def test_one_binding_for_every_kernel_module() -> None:
    # The options and C functions the kernels compile with are the shared module's.
    for mod in (hyst_plant, hyst_models.common, hyst_models.arm, laws.common):
        assert mod.kernel is numba_jit.kernel
    for mod in (hyst_plant, hyst_models.arm, laws, laws.pid, laws.command_filter):
        assert mod.inline_kernel is numba_jit.inline_kernel
    # The steps a driver calls every period are inlined into it (their named tuples are not
    # passed through a call each time).
    assert laws.pid.step.targetoptions['inline'] == 'always'
    assert hyst_plant.plant_step.targetoptions['inline'] == 'always'
    assert laws.pid.step._cache.cache_path  # cached on disk as every kernel
    assert laws.common.c_exp is hysteresis.c_exp is numba_jit.c_exp
    assert hyst_models.common.c_sin is hyst_models.arm.c_sin is numba_jit.c_sin
    assert numba_jit.KERNEL_OPTIONS['fastmath'] is False
    assert numba_jit.KERNEL_OPTIONS['cache'] is True


@pytest.mark.parametrize('method', sorted(FIELD_LAYOUTS))
@pytest.mark.parametrize('n', [2, 3, 5])
def test_each_law_s_diagnostics_are_the_oracle_s_fields(method: str, n: int) -> None:
    law = law_module(method)
    names = field_names(method, n)
    assert method_fields(method, n) == names
    d = new_diagnostics(law.Diagnostics, law.FIELDS, n)
    assert sum(a.size for a in d) == len(names)
    assert tuple(d._fields) == tuple(b.name for b in law.FIELDS)
    for block, values in zip(law.FIELDS, d):
        got = block.names(n)
        assert len(got) == values.size
        assert all(name == block.name or name.startswith(f'{block.name}_') for name in got)


def test_field_names_of_an_unknown_method_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        field_names('nope', 2)


def test_every_registered_model_steps() -> None:
    # warm_up and the batch engine take the models from MODELS: each one builds its
    # constants and steps.
    for cls, module in MODELS.items():
        model = cls()
        p = plant_params(model, LinearActuator(2.0), np.full(model.order, 0.1), 2)
        assert isinstance(p.model, module.Params) and len(p.initial_state) == model.order
        plant = Plant(model, LinearActuator(2.0), np.full(model.order, 0.1), 2)
        assert plant.step(0.5, 0.0, 1e-3) == 1.0


def test_pack_model_names_an_unknown_model_and_actuator() -> None:
    cfg = load_run_config()
    model = cfg.plant.build_model()

    class Other:
        order = 2
        control_gains = (1.0, 1.0)

    with pytest.raises(ValueError, match='no compiled kernel for plant model Other'):
        plant_params(Other(), LinearActuator(1.0), (0.0, 0.0), 1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match='no compiled kernel for actuator Other'):
        plant_params(model, Other(), (0.0, 0.0), 1)
    with pytest.raises(ValueError, match='initial_state must have 2 entries, got 3'):
        plant_params(model, LinearActuator(1.0), (0.0, 0.0, 0.0), 1)
