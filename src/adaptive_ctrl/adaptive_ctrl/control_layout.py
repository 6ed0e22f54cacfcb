"""
The packed form of a controller config for the kernels of :mod:`adaptive_ctrl.control_kernel`.

Controller parameters ``cp`` (:func:`pack_controller`): the header ``C_*``, then ``k_i`` (n),
``2 a_i^2`` (n, computed in Python exactly as the oracle does), ``g_i`` (n), the sine
amplitudes, frequencies and phases (m each), the RBF centres (l rows of n). Its layout slots
(:func:`set_layout`) say where the sines and centres are, the parts of the controller state
``cs`` (:func:`state_layout`) and each block of the diagnostics, whose order is the one
declaration :data:`adaptive_ctrl.controllers.FIELD_LAYOUTS`. The method codes ``METHOD_*`` are
the registry's (:attr:`adaptive_ctrl.methods.Method.code`). The kernels compile these
constants in (their cache is guarded on this file and the registry's). No numba, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.controllers import (
    FIELD_LAYOUTS,
    field_names,
    field_offsets,
    make_controller,
    pid_limit,
)
from adaptive_ctrl.methods import BY_NAME, COMMAND_FILTER, DSC, METHODS, PID
from adaptive_ctrl.rbf import GaussianRBF

FloatArray = npt.NDArray[np.float64]

METHOD_COMMAND_FILTER = BY_NAME[COMMAND_FILTER].code
METHOD_DSC = BY_NAME[DSC].code
METHOD_PID = BY_NAME[PID].code
METHOD_CODES = {m.name: m.code for m in METHODS}
REF_SINES = 0
REF_STEP = 1

# Parameter vector header.
C_METHOD = 0
C_ORDER = 1
C_SIGN = 2  # s of s g_{i-1} e_{i-1}: -1 corrected, +1 paper_printed
C_GAMMA = 3  # known hysteresis slope gamma
C_OMEGA = 4  # command filter omega_n [rad/s]
C_TAU = 5  # command filter damping tau
C_TF = 6  # DSC filter time constant T_f [s]
C_RHO = 7  # sigma-modification rho of (3.29)
C_BETA = 8  # adaptation gain beta of (3.29)
C_LIMIT = 9  # output limit on v (0: none)
C_INV_ETA2 = 10  # 1 / eta^2
C_N_CENTRES = 11  # l
C_REF_KIND = 12
C_REF_OFFSET = 13
C_STEP_HEIGHT = 14
C_STEP_START = 15
C_STEP_RISE = 16
C_N_TERMS = 17  # m, sine terms
C_TWO = 18  # the exponent 2.0, read at run time so z ** 2 stays a C pow call
# Layout slots (indices into cp and cs, exact floats), written by set_layout.
C_O_SINES = 19  # cp index of the first sine amplitude
C_O_CENTRES = 20  # cp index of the first RBF centre
C_S_XI = 21  # cs index of xi_1 (-1: none)
C_S_FILTERS = 22  # cs index of the first filter's state
C_S_WIDTH = 23  # values per filter state
C_S_USED = 24  # cs[1:C_S_USED] is the controller state
C_N_THETA = 25  # theta estimates at cs[1:1 + C_N_THETA]
# PID baseline.
C_KP = 26  # K_p
C_KI = 27  # K_i
C_KD = 28  # K_d
C_PID_LIMIT = 29  # the clip on v: output_limit if set, else command_limit
# The offset of each block of the diagnostics (-1: the method has none).
FIELD_SLOTS: tuple[str, ...] = ('time_s', 'zeta_d', 'dzeta_d', 'e', 'zeta_c', 'dzeta_c', 'alpha')
FIELD_SLOTS += ('xi', 'z', 'theta_hat', 'v')
FIELD_SLOTS += ('e_1', 'de_1', 'int_e_1', 'p_term', 'i_term', 'd_term')
(C_F_TIME, C_F_ZD, C_F_DZD, C_F_E, C_F_ZC, C_F_DZC, C_F_ALPHA, C_F_XI, C_F_Z, C_F_THETA, C_F_V) = (
    range(30, 41)
)
(C_F_E1, C_F_DE1, C_F_INT, C_F_P, C_F_I, C_F_D) = range(41, 30 + len(FIELD_SLOTS))
C_HEADER = 30 + len(FIELD_SLOTS)
if {b.name for layout in FIELD_LAYOUTS.values() for b in layout} != set(FIELD_SLOTS):
    raise AssertionError('FIELD_SLOTS must name every block of controllers.FIELD_LAYOUTS')

# The controller state vector.
S_INIT = 0
S_THETA = 1
S_INTEGRAL = 1  # PID: the integral of e_1


def state_size(order: int) -> int:
    """Return the length of the controller state (and work) vector for ``order`` states."""
    return 3 * order


def n_fields(method: str, order: int) -> int:
    """Return the number of diagnostic values of ``method`` for ``order`` states."""
    return len(field_names(method, order))


def state_layout(method: str, n: int) -> tuple[int, int, int, int, int]:
    """
    Return the cs slots of ``method``: (xi_1, first filter, width, used, thetas).

    ``cs[0]``: filters initialised (0/1); the theta estimates from ``cs[1]``; command filter:
    ``xi`` at ``cs[2:2+n]``, then ``(chi_1, chi_2)`` per filter; DSC: ``chi`` per filter.
    """
    if method == COMMAND_FILTER:
        return 2, 2 + n, 2, 3 * n, 1
    if method == PID:
        return -1, 2, 0, 2, 0
    return -1, 1 + n, 1, 2 * n, n


def set_layout(cp: FloatArray, method: str, n: int, m: int) -> None:
    """Write the layout slots of ``method`` for ``n`` states and ``m`` sine terms into ``cp``."""
    cp[C_O_SINES] = C_HEADER + 3 * n
    cp[C_O_CENTRES] = C_HEADER + 3 * n + 3 * m
    cp[C_S_XI : C_N_THETA + 1] = state_layout(method, n)
    offsets = field_offsets(method, n)
    for slot, name in enumerate(FIELD_SLOTS):
        cp[C_F_TIME + slot] = offsets[name][0] if name in offsets else -1
    if method == PID:
        # C_F_E is where every method's e_1 is (the batch engine reads it there).
        cp[C_F_E] = cp[C_F_E1]


def pack_params(cfg: ControllerConfig, rbf: GaussianRBF) -> FloatArray:
    """Return the parameter vector of ``cfg`` with the RBF centres of ``rbf``."""
    n = cfg.order
    m = len(cfg.reference_amplitudes_rad)
    centres = np.ascontiguousarray(rbf.centres, dtype=np.float64)
    n_c = int(centres.shape[0])
    cp = np.zeros(C_HEADER + 3 * n + 3 * m + n_c * n)
    cp[C_METHOD] = METHOD_CODES[cfg.method]
    cp[C_ORDER] = n
    cp[C_SIGN] = cfg.cross_sign
    cp[C_GAMMA] = cfg.hysteresis_gamma
    cp[C_OMEGA] = cfg.filter_omega_n_rad_s
    cp[C_TAU] = cfg.filter_tau
    cp[C_TF] = cfg.dsc_filter_time_constant_s
    cp[C_RHO] = cfg.adaptation_rho
    cp[C_BETA] = cfg.adaptation_beta
    cp[C_LIMIT] = cfg.output_limit
    cp[C_KP] = cfg.pid_kp
    cp[C_KI] = cfg.pid_ki
    cp[C_KD] = cfg.pid_kd
    cp[C_PID_LIMIT] = pid_limit(cfg)
    cp[C_INV_ETA2] = 1.0 / (rbf.width * rbf.width)
    cp[C_N_CENTRES] = n_c
    cp[C_REF_KIND] = REF_STEP if cfg.reference_kind == 'step' else REF_SINES
    cp[C_REF_OFFSET] = cfg.reference_offset_rad
    cp[C_STEP_HEIGHT] = cfg.reference_step_height_rad
    cp[C_STEP_START] = cfg.reference_step_start_s
    cp[C_STEP_RISE] = cfg.reference_step_rise_s
    cp[C_N_TERMS] = m
    cp[C_TWO] = 2.0
    set_layout(cp, cfg.method, n, m)
    o = C_HEADER
    cp[o : o + n] = cfg.gains_k
    # 2 a_i^2 with Python's float power, the oracle's expression (2.0 * a[i] ** 2).
    cp[o + n : o + 2 * n] = [2.0 * a**2 for a in cfg.gains_a]
    cp[o + 2 * n : o + 3 * n] = cfg.control_gains_g
    o = int(cp[C_O_SINES])
    cp[o : o + m] = cfg.reference_amplitudes_rad
    cp[o + m : o + 2 * m] = cfg.reference_frequencies_rad_s
    cp[o + 2 * m : o + 3 * m] = cfg.reference_phases_rad
    cp[int(cp[C_O_CENTRES]) :] = centres.ravel()
    return cp


@dataclass(frozen=True)
class ControllerLayout:
    """A packed controller: parameter vector, diagnostic names and the RBF network."""

    params: FloatArray
    field_names: tuple[str, ...]
    rbf: GaussianRBF


def controller_layout(cfg: ControllerConfig) -> ControllerLayout:
    """
    Validate ``cfg`` exactly as the readable controller does and return its packed form.

    :raises ValueError: where :func:`~adaptive_ctrl.controllers.make_controller` raises.
    """
    ref = make_controller(cfg)
    return ControllerLayout(pack_params(cfg, ref.rbf), ref.field_names, ref.rbf)


def pack_controller(cfg: ControllerConfig) -> FloatArray:
    """Return the parameter vector of ``cfg`` (validated as by ``make_controller``)."""
    return controller_layout(cfg).params


def reference_key(cp: FloatArray) -> tuple[float, ...]:
    """Return the packed reference of ``cp`` (kind, offset, step, sine terms) as a key."""
    m = int(cp[C_N_TERMS])
    o = int(cp[C_O_SINES])
    return tuple(cp[C_REF_KIND : C_N_TERMS + 1].tolist()) + tuple(cp[o : o + 3 * m].tolist())
