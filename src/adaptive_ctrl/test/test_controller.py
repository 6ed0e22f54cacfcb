"""Smoke test: the paper's controller and reference give their known answers."""

import math

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.controller import Controller
from adaptive_ctrl.laws.common import reference_eval, reference_params
from adaptive_ctrl.methods import PROPOSED
from hyst_node_common.param_file import default_param_file, load_param_file, node_section


def paper_config() -> ControllerConfig:
    """Return the controller config of the paper example (config/paper.yaml)."""
    section = node_section(load_param_file(default_param_file()), '/controller')
    values = {**ControllerConfig.DEFAULTS, **section, 'method': PROPOSED}
    return ControllerConfig.from_params(values)


def test_first_command_of_the_paper_example() -> None:
    """Start from e_1(0) = 0.5 rad: the first command is -6.06061 (README table)."""
    ctrl = Controller(paper_config())
    step = ctrl.step(0.0, [0.5, 0.0], 1e-3)
    assert math.isclose(step.v, -6.06061, rel_tol=1e-6)
    assert step.values[ctrl.field_names.index('e_1')] == 0.5


def test_paper_reference() -> None:
    """Return zeta_d = 0.5 sin 2t and its derivative (the paper's reference)."""
    value, rate = reference_eval(reference_params(paper_config()), math.pi / 4.0)
    assert math.isclose(value, 0.5, rel_tol=1e-12)
    assert math.isclose(rate, 0.0, abs_tol=1e-12)
