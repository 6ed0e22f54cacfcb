"""Smoke test: the command filter (3.1)-(3.2) and the reference give their known answers."""

import math

from adaptive_ctrl.command_filter import SecondOrderCommandFilter
from adaptive_ctrl.reference import make_reference


def test_filter_settles_on_a_constant_input() -> None:
    """Track a constant virtual control: zeta_c -> alpha and its derivative -> 0."""
    flt = SecondOrderCommandFilter(omega_n=50.0, tau=0.9)
    chi_1, chi_2 = flt.state_or_initial(0.0)
    for _ in range(5000):
        chi_1, chi_2 = flt.advanced(chi_1, chi_2, 1.0, 1e-3)
    zeta_c, dzeta_c = flt.output(chi_1, chi_2)
    assert math.isclose(zeta_c, 1.0, abs_tol=1e-9)
    assert math.isclose(dzeta_c, 0.0, abs_tol=1e-7)


def test_paper_reference() -> None:
    """Return zeta_d = 0.5 sin 2t and its derivative (the paper's reference)."""
    ref = make_reference('sine', [0.5], [2.0], [0.0], 0.0, 0.0, 0.0, 1.0)
    value, rate = ref(math.pi / 4.0)
    assert math.isclose(value, 0.5, rel_tol=1e-12)
    assert math.isclose(rate, 0.0, abs_tol=1e-12)
