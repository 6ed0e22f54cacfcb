"""
The controllers: the paper's command-filter controller and the baselines DSC and PID.

The two adaptive ones work for any plant order n >= 2 of the class (2.1) with known constant
gains g_i and hysteresis slope gamma; the PID uses zeta_1, zeta_2 and g_1 only. They hold
explicit state, are advanced once per control period by ``step(t_s, state, dt_s)``
(forward Euler on the controller states) and are cleared by ``reset()``. None imports ROS.

Proposed method (SPEC.md, eqs. (3.1)-(3.8), (3.29)); symbols as in the paper, with the
compensated errors named ``z_i = e_i - xi_i`` (the paper's v_i) to keep them apart from the
command ``v``:

    e_1 = zeta_1 - zeta_d,  e_i = zeta_i - zeta_{i,c}
    alpha_1 = (-k_1 e_1 - z_1 + dzeta_d - z_1 theta S_1) / g_1
    alpha_i = (-k_i e_i - z_i + s g_{i-1} e_{i-1} + dzeta_{i,c} - z_i theta S_i) / g_i
    v       = (-k_n e_n - z_n + s g_{n-1} e_{n-1} + dzeta_{n,c} - z_n theta S_n) / (g_n gamma)
    dtheta  = sum_i beta z_i^2 S_i - rho theta,    S_i = P^T P / (2 a_i^2)

with s = -1 (corrected, default) or +1 (as printed). DSC baseline: first-order filters, no
compensation, one adaptive parameter per step (SPEC.md reconstruction); its recursion is the
same with e_i = zeta_i - chi_i, z_i = e_i and theta_i in place of theta.

PID baseline (:class:`PIDController`): ``v = -K_p e_1 - K_i int e_1 dt - K_d de_1`` with
``de_1 = g_1 zeta_2 - dzeta_d`` (measured velocity, reference rate), clipped to the same limit
as the others, conditional-integration anti-windup.

The diagnostic values of a step follow :data:`FIELD_LAYOUTS`; the compiled laws declare the
same order in their ``FIELDS`` (:mod:`adaptive_ctrl.laws`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import chain
import math
from typing import NamedTuple, Protocol, TypeAlias

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.controller import ControllerDiverged, ControlStep
from adaptive_ctrl.methods import BUILTIN_METHODS, COMMAND_FILTER, DSC, PID
from oracle.command_filter import FirstOrderFilter, SecondOrderCommandFilter
from oracle.rbf import GaussianRBF
from oracle.reference import reference_of

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FieldBlock:
    """
    A block of diagnostic fields: the scalar ``name``, or ``name_i`` for ``i = first..n + last``.

    :param name: the field, or the prefix of the indexed fields.
    :param first: the first index i; 0 for a scalar.
    :param last: the last index relative to n (0: n, -1: n - 1).
    """

    name: str
    first: int = 0
    last: int = 0

    def names(self, n: int) -> tuple[str, ...]:
        """Return the field names of the block for ``n`` states."""
        if not self.first:
            return (self.name,)
        return tuple(f'{self.name}_{i}' for i in range(self.first, n + self.last + 1))


_COMMON_FIELDS = (
    FieldBlock('time_s'),
    FieldBlock('zeta_d'),
    FieldBlock('dzeta_d'),
    FieldBlock('e', 1),
    FieldBlock('zeta_c', 2),
    FieldBlock('dzeta_c', 2),
    FieldBlock('alpha', 1, -1),
)
# The diagnostic fields of each method in data order (DSC: e_i are its surfaces s_i, zeta_c_i
# and dzeta_c_i its filter outputs chi and dchi/dt).
FIELD_LAYOUTS: dict[str, tuple[FieldBlock, ...]] = {
    COMMAND_FILTER: _COMMON_FIELDS
    + (FieldBlock('xi', 1), FieldBlock('z', 1), FieldBlock('theta_hat'), FieldBlock('v')),
    DSC: _COMMON_FIELDS + (FieldBlock('theta_hat', 1), FieldBlock('v')),
    # PID: e_1 and its rate de_1 = g_1 zeta_2 - dzeta_d, the integral of e_1 used in this
    # step [rad s], the three terms of v and v.
    PID: tuple(
        FieldBlock(name)
        for name in (
            'time_s',
            'zeta_d',
            'dzeta_d',
            'e_1',
            'de_1',
            'int_e_1',
            'p_term',
            'i_term',
            'd_term',
            'v',
        )
    ),
}


_BLOCKS = {method: tuple(b.name for b in layout) for method, layout in FIELD_LAYOUTS.items()}


def _layout(method: str) -> tuple[FieldBlock, ...]:
    """Return the field layout of ``method``; ValueError for an unknown method."""
    try:
        return FIELD_LAYOUTS[method]
    except KeyError:
        raise ValueError(f'unknown method {method!r}') from None


def field_names(method: str, n: int) -> tuple[str, ...]:
    """Return the diagnostic field names of ``method`` for ``n`` states, in data order."""
    return tuple(name for block in _layout(method) for name in block.names(n))


def field_offsets(method: str, n: int) -> dict[str, tuple[int, int]]:
    """Return block name -> (index of its first value, number of values) for ``n`` states."""
    offsets: dict[str, tuple[int, int]] = {}
    start = 0
    for block in _layout(method):
        size = len(block.names(n))
        offsets[block.name] = (start, size)
        start += size
    return offsets


def make_rbf(cfg: ControllerConfig) -> GaussianRBF:
    """Return the RBF network over the whole state (nonstrict feedback: X = zeta)."""
    return GaussianRBF.grid(
        cfg.rbf_grid_min, cfg.rbf_grid_max, cfg.rbf_points_per_dim, cfg.order, cfg.rbf_width
    )


class ControllerBase:
    """
    What every controller of a config shares, readable or compiled.

    The config and its live change, the reference, the RBF network, the state check and the
    Lyapunov function of the compensated errors.
    """

    method: str
    field_names: tuple[str, ...]

    def __init__(self, cfg: ControllerConfig) -> None:
        """Take ``cfg``: build its reference and RBF network (ValueError where they fail)."""
        self._cfg = cfg
        self._reference = reference_of(cfg)
        self.rbf = make_rbf(cfg)
        self.n = cfg.order
        self.steps = 0

    @property
    def config(self) -> ControllerConfig:
        """Return the active configuration."""
        return self._cfg

    def reconfigure(self, cfg: ControllerConfig) -> None:
        """
        Switch to ``cfg`` from the next step on, keeping the controller state.

        Only the live parameters (gains k_i, a_i, rho, beta, reference) may differ.
        :raises ValueError: if a read-only parameter differs.
        """
        self._cfg.check_live_change(cfg)
        reference = reference_of(cfg)
        self._cfg = cfg
        self._reference = reference

    def _check_state(self, state: Sequence[float] | FloatArray) -> FloatArray:
        """Return ``state`` as a contiguous float64 array; ValueError if bad (shape, finite)."""
        x = np.asarray(state, dtype=np.float64)
        if x.shape != (self.n,):
            raise ValueError(f'state must have {self.n} entries, got shape {x.shape}')
        if not np.all(np.isfinite(x)):
            raise ValueError(f'state must be finite, got {x.tolist()}')
        return np.ascontiguousarray(x)

    def _lyapunov(
        self,
        t_s: float,
        state: Sequence[float] | FloatArray,
        xi: FloatArray,
        zeta_c: Sequence[float],
    ) -> float:
        """Return V_n = 1/2 sum z_i^2, z_i = x_i - zeta_{i,c} - xi_i (zeta_{1,c} = zeta_d)."""
        x = self._check_state(state)
        zd, _ = self._reference(t_s)
        total = 0.5 * (x[0] - zd - xi[0]) ** 2
        for i in range(1, self.n):
            total += 0.5 * (x[i] - zeta_c[i - 1] - xi[i]) ** 2
        return float(total)


class CommandFilter(Protocol):
    """What the recursion needs of a filter: its outputs for the virtual control it filters."""

    def reset(self) -> None:
        """Forget the state."""
        ...

    def outputs(self, alpha: float) -> tuple[float, float]:
        """Return ``(zeta_c, dzeta_c/dt)`` (of the initial state for ``alpha`` if unset)."""
        ...


class VirtualControls(NamedTuple):
    """
    The recursion of one step (index i = 0..n-1 for step i + 1).

    ``zc[0]``, ``dzc[0]`` are zeta_d and its rate, ``zc[i]`` the filter output zeta_{i+1,c};
    ``alpha`` holds alpha_1..alpha_{n-1}; ``v`` is the law's output before the limit.
    """

    e: FloatArray
    z: FloatArray
    zc: FloatArray
    dzc: FloatArray
    alpha: FloatArray
    v: float


# The method's own diagnostic blocks and the commit of its next state (None: not finite).
Advance = tuple[dict[str, Sequence[float]], Callable[[], None] | None]


class _RecursiveController(ControllerBase):
    """The readable step: the virtual-control recursion, then the method's own update."""

    filters: Sequence[CommandFilter]

    def __init__(self, cfg: ControllerConfig) -> None:
        """Create the controller in its initial state (estimates 0, filters unset)."""
        super().__init__(cfg)
        self.filters = self.make_filters(cfg)
        self.field_names = field_names(self.method, self.n)
        self._clear_estimates()

    @staticmethod
    def make_filters(cfg: ControllerConfig) -> Sequence[CommandFilter]:
        """Return the n - 1 filters of the method (ValueError for bad filter parameters)."""
        raise NotImplementedError

    def reset(self) -> None:
        """Return to the initial state."""
        for f in self.filters:
            f.reset()
        self._clear_estimates()
        self.steps = 0

    def _clear_estimates(self) -> None:
        """Set the method's own state (compensation, estimates) to its initial value."""
        raise NotImplementedError

    def step(self, t_s: float, state: Sequence[float] | FloatArray, dt_s: float) -> ControlStep:
        """
        Compute the command at ``t_s`` from the measured ``state``; advance by ``dt_s``.

        :raises ValueError: bad state (wrong length, non-finite); nothing changes.
        :raises ControllerDiverged: non-finite result; nothing changes.
        """
        x = self._check_state(state)
        zd, dzd = self._reference(t_s)
        ptp = self.rbf.squared_norm(x)
        law = self._virtual_controls(x, zd, dzd, ptp)
        v_out, limited = self._finish(law.v)
        own, commit = self._advance(law, ptp, dt_s)
        if commit is None:
            raise ControllerDiverged(f'controller state became non-finite at t = {t_s!r} s')
        blocks: dict[str, Sequence[float]] = {
            'time_s': (t_s,),
            'zeta_d': (zd,),
            'dzeta_d': (dzd,),
            'e': law.e.tolist(),
            'zeta_c': law.zc[1:].tolist(),
            'dzeta_c': law.dzc[1:].tolist(),
            'alpha': law.alpha[: self.n - 1].tolist(),
            'v': (v_out,),
        }
        blocks.update(own)
        values = tuple(chain.from_iterable(map(blocks.__getitem__, _BLOCKS[self.method])))
        commit()
        self.steps += 1
        return ControlStep(v_out, values, limited)

    def _estimates(self) -> tuple[FloatArray | None, Sequence[float] | FloatArray]:
        """Return the compensation signals xi_i (None: none) and theta of each step i."""
        raise NotImplementedError

    def _advance(self, law: VirtualControls, ptp: float, dt_s: float) -> Advance:
        """Return the method's own diagnostic blocks and the commit of its next state."""
        raise NotImplementedError

    def _virtual_controls(
        self, x: FloatArray, zd: float, dzd: float, ptp: float
    ) -> VirtualControls:
        """
        Return the recursion (3.3)-(3.8) of one step; the filters' states stay as they are.

        ``alpha_i = (-k_i e_i - z_i + s g_{i-1} e_{i-1} + dzeta_{i,c} - z_i theta_i S_i) / g_i``
        (no cross term for i = 1, ``zeta_{1,c} = zeta_d``), the last one divided by
        ``g_n gamma`` instead: ``v``.
        """
        cfg = self._cfg
        n, g, k, a = self.n, cfg.control_gains_g, cfg.gains_k, cfg.gains_a
        sign = cfg.cross_sign
        xi, theta = self._estimates()
        e = np.empty(n)
        z = np.empty(n)
        zc = np.empty(n)
        dzc = np.empty(n)
        alpha = np.empty(max(n - 1, 1))
        zc[0], dzc[0] = zd, dzd
        v = 0.0
        for i in range(n):
            if i > 0:
                zc[i], dzc[i] = self.filters[i - 1].outputs(float(alpha[i - 1]))
            e[i] = x[i] - zc[i]
            z[i] = e[i] if xi is None else e[i] - xi[i]
            common = -k[i] * e[i] - z[i]
            if i > 0:
                common = common + sign * g[i - 1] * e[i - 1]
            common = common + dzc[i] - z[i] * theta[i] * ptp / (2.0 * a[i] ** 2)
            if i < n - 1:
                alpha[i] = common / g[i]
            else:
                v = common / (g[i] * cfg.hysteresis_gamma)
        return VirtualControls(e, z, zc, dzc, alpha, v)

    def _finish(self, v: float) -> tuple[float, bool]:
        if not math.isfinite(v):
            raise ControllerDiverged(f'control law gave v = {v!r}')
        lim = self._cfg.output_limit
        if lim > 0.0 and abs(v) > lim:
            return math.copysign(lim, v), True
        return v, False


class CommandFilterController(_RecursiveController):
    """The paper's adaptive NN command-filter controller with error compensation (xi, theta)."""

    method = COMMAND_FILTER
    filters: list[SecondOrderCommandFilter]
    xi: FloatArray
    theta_hat: float

    @staticmethod
    def make_filters(cfg: ControllerConfig) -> list[SecondOrderCommandFilter]:
        """Return the n - 1 command filters (3.1)-(3.2) of ``cfg`` (ValueError: bad values)."""
        return [
            SecondOrderCommandFilter(cfg.number('filter_omega_n_rad_s'), cfg.number('filter_tau'))
            for _ in range(cfg.order - 1)
        ]

    def _clear_estimates(self) -> None:
        self.xi = np.zeros(self.n)
        self.theta_hat = 0.0

    def _estimates(self) -> tuple[FloatArray | None, Sequence[float] | FloatArray]:
        return self.xi, (self.theta_hat,) * self.n

    def _advance(self, law: VirtualControls, ptp: float, dt_s: float) -> Advance:
        """Return the blocks and the commit of xi (3.3)-(3.5), theta (3.29) and the filters."""
        cfg = self._cfg
        n, g, k, a = self.n, cfg.control_gains_g, cfg.gains_k, cfg.gains_a
        xi, theta, z, zc, alpha = self.xi, self.theta_hat, law.z, law.zc, law.alpha
        dxi = np.empty(n)
        for i in range(n):
            d = -k[i] * xi[i]
            if i > 0:
                d -= g[i - 1] * xi[i - 1]
            if i < n - 1:
                d += g[i] * xi[i + 1] + g[i] * (zc[i + 1] - alpha[i])
            dxi[i] = d
        dtheta = (
            sum(cfg.adaptation_beta * z[i] ** 2 * ptp / (2.0 * a[i] ** 2) for i in range(n))
            - cfg.adaptation_rho * theta
        )
        new_xi = xi + dt_s * dxi
        new_theta = theta + dt_s * dtheta
        new_chi = [f.next_state(float(alpha[i]), dt_s) for i, f in enumerate(self.filters)]
        own: dict[str, Sequence[float]] = {
            'xi': xi.tolist(),
            'z': z.tolist(),
            'theta_hat': (theta,),
        }
        if not (
            np.all(np.isfinite(new_xi))
            and math.isfinite(new_theta)
            and all(math.isfinite(c1) and math.isfinite(c2) for c1, c2 in new_chi)
        ):
            return own, None

        def commit() -> None:
            self.xi = new_xi
            self.theta_hat = new_theta
            for f, (c1, c2) in zip(self.filters, new_chi):
                f.set_state(c1, c2)

        return own, commit

    def lyapunov(self, t_s: float, state: Sequence[float] | FloatArray) -> float:
        """Return V_n = 1/2 sum z_i^2 for the current controller state (no side effects)."""
        return self._lyapunov(t_s, state, self.xi, [f.chi_1 for f in self.filters])


class DSCController(_RecursiveController):
    """
    Dynamic-surface baseline ("existing method [20]"): a reconstruction, see SPEC.md.

    First-order filters ``T_f dchi/dt + chi = alpha_i``, surfaces ``s_1 = zeta_1 - zeta_d``,
    ``s_i = zeta_i - chi^(i-1)``, one adaptive parameter per step.
    """

    method = DSC
    filters: list[FirstOrderFilter]
    theta_hat: FloatArray

    @staticmethod
    def make_filters(cfg: ControllerConfig) -> list[FirstOrderFilter]:
        """Return the n - 1 first-order filters of ``cfg`` (ValueError: bad time constant)."""
        return [
            FirstOrderFilter(cfg.number('dsc_filter_time_constant_s'))
            for _ in range(cfg.order - 1)
        ]

    def _clear_estimates(self) -> None:
        self.theta_hat = np.zeros(self.n)

    def _estimates(self) -> tuple[FloatArray | None, Sequence[float] | FloatArray]:
        return None, self.theta_hat

    def _advance(self, law: VirtualControls, ptp: float, dt_s: float) -> Advance:
        """Return the blocks and the commit of theta_i and the filters (forward Euler)."""
        cfg = self._cfg
        a, th, s, alpha = cfg.gains_a, self.theta_hat, law.e, law.alpha
        dth = np.array(
            [
                cfg.adaptation_beta * s[i] ** 2 * ptp / (2.0 * a[i] ** 2)
                - cfg.adaptation_rho * th[i]
                for i in range(self.n)
            ]
        )
        new_th = th + dt_s * dth
        new_chi = [f.next_state(float(alpha[i]), dt_s)[0] for i, f in enumerate(self.filters)]
        own: dict[str, Sequence[float]] = {'theta_hat': th.tolist()}
        if not (np.all(np.isfinite(new_th)) and all(math.isfinite(c) for c in new_chi)):
            return own, None

        def commit() -> None:
            self.theta_hat = new_th
            for f, c in zip(self.filters, new_chi):
                f.set_state(c)

        return own, commit


def pid_limit(cfg: ControllerConfig) -> float:
    """Return the PID's clip on ``v``: ``output_limit`` if set (> 0), else ``command_limit``."""
    return cfg.output_limit if cfg.output_limit > 0.0 else cfg.command_limit


class PIDController(ControllerBase):
    """
    PID baseline on the tracking error, with conditional-integration anti-windup.

    ``e_1 = zeta_1 - zeta_d``, ``de_1 = g_1 zeta_2 - dzeta_d`` (the measured velocity and the
    reference generator's rate: no differentiation of data) and
    ``v = -K_p e_1 - K_i I - K_d de_1`` with ``I`` the integral of e_1 (forward Euler). ``v``
    is clipped to :func:`pid_limit`, the limit the other methods are held to (``output_limit``
    if set, else the node's ``command_limit``). Anti-windup by conditional integration: while
    ``v`` is clipped, the integral is held wherever ``e_1`` would drive it further into the
    limit (``e_1 v < 0``) and integrates where it unwinds it; it never grows in the clipped
    direction. No model, no RBF network (built by the base class, not used).
    """

    method = PID

    def __init__(self, cfg: ControllerConfig) -> None:
        """Create the controller in its initial state (integral 0)."""
        super().__init__(cfg)
        self.integral = 0.0
        self.field_names = field_names(self.method, self.n)

    @staticmethod
    def make_filters(cfg: ControllerConfig) -> list[FirstOrderFilter]:
        """Return no filters: the PID has none (the same interface as the other methods)."""
        return []

    def reset(self) -> None:
        """Return to the initial state."""
        self.integral = 0.0
        self.steps = 0

    def step(self, t_s: float, state: Sequence[float] | FloatArray, dt_s: float) -> ControlStep:
        """
        Compute the command at ``t_s`` from the measured ``state``; advance by ``dt_s``.

        :raises ValueError: bad state (wrong length, non-finite); nothing changes.
        :raises ControllerDiverged: non-finite result; nothing changes.
        """
        cfg = self._cfg
        x = self._check_state(state)
        zd, dzd = self._reference(t_s)
        # Python floats: an overflow gives inf (ControllerDiverged below), not a warning.
        e1 = float(x[0]) - zd
        de1 = cfg.control_gains_g[0] * float(x[1]) - dzd
        integral = self.integral
        p_term = -cfg.number('pid_kp') * e1
        i_term = -cfg.number('pid_ki') * integral
        d_term = -cfg.number('pid_kd') * de1
        v = p_term + i_term + d_term
        if not math.isfinite(v):
            raise ControllerDiverged(f'control law gave v = {v!r}')
        lim = pid_limit(cfg)
        limited = abs(v) > lim
        v_out = math.copysign(lim, v) if limited else v
        # Conditional integration: held while clipped and e_1 would push v further out.
        new_integral = integral if limited and e1 * v < 0.0 else integral + dt_s * e1
        if not math.isfinite(new_integral):
            raise ControllerDiverged(f'controller state became non-finite at t = {t_s!r} s')
        values = (t_s, zd, dzd, e1, de1, integral, p_term, i_term, d_term, v_out)
        self.integral = new_integral
        self.steps += 1
        return ControlStep(v_out, values, limited)


Controller = CommandFilterController | DSCController | PIDController
ControllerClass: TypeAlias = (
    type[CommandFilterController] | type[DSCController] | type[PIDController]
)
_CLASSES: dict[str, ControllerClass] = {
    cls.method: cls for cls in (CommandFilterController, DSCController, PIDController)
}
# The built-in methods (adaptive_ctrl.methods.BUILTIN_METHODS); an installed package's have none.
_BUILTIN = tuple(m.name for m in BUILTIN_METHODS)
if tuple(FIELD_LAYOUTS) != _BUILTIN or set(_CLASSES) != set(_BUILTIN):
    raise AssertionError('FIELD_LAYOUTS and the controller classes must cover BUILTIN_METHODS')


def controller_class(method: str) -> ControllerClass:
    """Return the readable controller class of ``method``; ValueError for another."""
    try:
        return _CLASSES[method]
    except KeyError:
        raise ValueError(f'unknown method {method!r}') from None


def make_controller(cfg: ControllerConfig) -> Controller:
    """Return the controller selected by ``cfg.method``."""
    return controller_class(cfg.method)(cfg)
