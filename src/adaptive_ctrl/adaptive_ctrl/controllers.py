"""
The adaptive controllers: the paper's command-filter controller and the DSC baseline.

Both work for any plant order n >= 2 of the class (2.1) with known constant gains g_i and
hysteresis slope gamma. They hold explicit state, are advanced once per control period by
``step(t_s, state, dt_s)`` (forward Euler on the controller states) and are cleared by
``reset()``. Neither imports ROS.

Proposed method (SPEC.md, eqs. (3.1)-(3.8), (3.29)); symbols as in the paper, with the
compensated errors named ``z_i = e_i - xi_i`` (the paper's v_i) to keep them apart from the
command ``v``:

    e_1 = zeta_1 - zeta_d,  e_i = zeta_i - zeta_{i,c}
    alpha_1 = (-k_1 e_1 - z_1 + dzeta_d - z_1 theta S_1) / g_1
    alpha_i = (-k_i e_i - z_i + s g_{i-1} e_{i-1} + dzeta_{i,c} - z_i theta S_i) / g_i
    v       = (-k_n e_n - z_n + s g_{n-1} e_{n-1} + dzeta_{n,c} - z_n theta S_n) / (g_n gamma)
    dtheta  = sum_i beta z_i^2 S_i - rho theta,    S_i = P^T P / (2 a_i^2)

with s = -1 (corrected, default) or +1 (as printed). DSC baseline: first-order filters, no
compensation, one adaptive parameter per step (SPEC.md reconstruction).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
import numpy.typing as npt

from adaptive_ctrl.command_filter import FirstOrderFilter, SecondOrderCommandFilter
from adaptive_ctrl.config import ControllerConfig
from adaptive_ctrl.rbf import GaussianRBF

FloatArray = npt.NDArray[np.float64]


class ControllerDiverged(ArithmeticError):
    """The control law produced a non-finite value; the controller state was not changed."""


@dataclass(frozen=True)
class ControlStep:
    """
    Result of one control step.

    :param v: the command (hysteresis input), finite, after the optional output limit.
    :param values: diagnostic values, aligned with the controller's ``field_names``.
    :param limited: True if the output limit clipped ``v``.
    """

    v: float
    values: tuple[float, ...]
    limited: bool


def _common_fields(n: int) -> tuple[str, ...]:
    """Return the diagnostic fields both controllers publish first, in data order."""
    return (
        ('time_s', 'zeta_d', 'dzeta_d')
        + tuple(f'e_{i}' for i in range(1, n + 1))
        + tuple(f'zeta_c_{i}' for i in range(2, n + 1))
        + tuple(f'dzeta_c_{i}' for i in range(2, n + 1))
        + tuple(f'alpha_{i}' for i in range(1, n))
    )


def make_rbf(cfg: ControllerConfig) -> GaussianRBF:
    """Return the RBF network over the whole state (nonstrict feedback: X = zeta)."""
    return GaussianRBF.grid(
        cfg.rbf_grid_min, cfg.rbf_grid_max, cfg.rbf_points_per_dim, cfg.order, cfg.rbf_width
    )


class _ControllerBase:
    """Shared parts: config, reference, RBF network, state checks, output limit."""

    def __init__(self, cfg: ControllerConfig) -> None:
        self._cfg = cfg
        self._reference = cfg.reference()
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
        self._cfg = cfg
        self._reference = cfg.reference()

    def _check_state(self, state: Sequence[float] | FloatArray) -> FloatArray:
        x = np.asarray(state, dtype=np.float64)
        if x.shape != (self.n,):
            raise ValueError(f'state must have {self.n} entries, got shape {x.shape}')
        if not np.all(np.isfinite(x)):
            raise ValueError(f'state must be finite, got {x.tolist()}')
        return x

    def _finish(self, v: float) -> tuple[float, bool]:
        if not math.isfinite(v):
            raise ControllerDiverged(f'control law gave v = {v!r}')
        lim = self._cfg.output_limit
        if lim > 0.0 and abs(v) > lim:
            return math.copysign(lim, v), True
        return v, False


class CommandFilterController(_ControllerBase):
    """The paper's adaptive NN command-filter controller with error compensation."""

    def __init__(self, cfg: ControllerConfig) -> None:
        """Create the controller in its initial state (xi = 0, theta = 0)."""
        super().__init__(cfg)
        self.filters = [
            SecondOrderCommandFilter(cfg.filter_omega_n_rad_s, cfg.filter_tau)
            for _ in range(self.n - 1)
        ]
        self.xi = np.zeros(self.n)
        self.theta_hat = 0.0
        n = self.n
        self.field_names: tuple[str, ...] = (
            _common_fields(n)
            + tuple(f'xi_{i}' for i in range(1, n + 1))
            + tuple(f'z_{i}' for i in range(1, n + 1))
            + ('theta_hat', 'v')
        )

    def reset(self) -> None:
        """Return to the initial state."""
        for f in self.filters:
            f.reset()
        self.xi = np.zeros(self.n)
        self.theta_hat = 0.0
        self.steps = 0

    def step(self, t_s: float, state: Sequence[float] | FloatArray, dt_s: float) -> ControlStep:
        """
        Compute the command at ``t_s`` from the measured ``state``; advance by ``dt_s``.

        :raises ValueError: bad state (wrong length, non-finite); nothing changes.
        :raises ControllerDiverged: non-finite result; nothing changes.
        """
        x = self._check_state(state)
        cfg = self._cfg
        n, g, k, a = self.n, cfg.control_gains_g, cfg.gains_k, cfg.gains_a
        sign = cfg.cross_sign
        zd, dzd = self._reference(t_s)
        ptp = self.rbf.squared_norm(x)
        theta = self.theta_hat
        xi = self.xi
        e = np.empty(n)
        z = np.empty(n)
        zc = np.empty(n)  # zc[i] = zeta_{i+1,c} for i >= 1 (index 0 unused)
        dzc = np.empty(n)
        alpha = np.empty(max(n - 1, 1))
        chi: list[tuple[float, float]] = []
        e[0] = x[0] - zd
        z[0] = e[0] - xi[0]
        alpha[0] = (-k[0] * e[0] - z[0] + dzd - z[0] * theta * ptp / (2.0 * a[0] ** 2)) / g[0]
        v = 0.0
        for i in range(1, n):
            filt = self.filters[i - 1]
            chi.append(filt.state_or_initial(float(alpha[i - 1])))
            zc[i], dzc[i] = filt.output(*chi[i - 1])
            e[i] = x[i] - zc[i]
            z[i] = e[i] - xi[i]
            common = (
                -k[i] * e[i]
                - z[i]
                + sign * g[i - 1] * e[i - 1]
                + dzc[i]
                - z[i] * theta * ptp / (2.0 * a[i] ** 2)
            )
            if i < n - 1:
                alpha[i] = common / g[i]
            else:
                v = common / (g[i] * cfg.hysteresis_gamma)
        v_out, limited = self._finish(v)
        # Compensation signals (3.3)-(3.5).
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
        new_chi = [
            filt.advanced(c1, c2, float(alpha[i]), dt_s)
            for i, (filt, (c1, c2)) in enumerate(zip(self.filters, chi))
        ]
        if not (
            np.all(np.isfinite(new_xi))
            and math.isfinite(new_theta)
            and all(math.isfinite(c1) and math.isfinite(c2) for c1, c2 in new_chi)
        ):
            raise ControllerDiverged(f'controller state became non-finite at t = {t_s!r} s')
        values = (
            (t_s, zd, dzd)
            + tuple(e.tolist())
            + tuple(zc[1:].tolist())
            + tuple(dzc[1:].tolist())
            + tuple(alpha[: n - 1].tolist())
            + tuple(xi.tolist())
            + tuple(z.tolist())
            + (theta, v_out)
        )
        # Commit.
        self.xi = new_xi
        self.theta_hat = new_theta
        for filt, (c1, c2) in zip(self.filters, new_chi):
            filt.set_state(c1, c2)
        self.steps += 1
        return ControlStep(v_out, values, limited)

    def lyapunov(self, t_s: float, state: Sequence[float] | FloatArray) -> float:
        """Return V_n = 1/2 sum z_i^2 for the current controller state (no side effects)."""
        x = self._check_state(state)
        zd, _ = self._reference(t_s)
        total = 0.5 * (x[0] - zd - self.xi[0]) ** 2
        for i in range(1, self.n):
            zc = self.filters[i - 1].chi_1
            total += 0.5 * (x[i] - zc - self.xi[i]) ** 2
        return float(total)


class DSCController(_ControllerBase):
    """
    Dynamic-surface baseline ("existing method [20]"): a reconstruction, see SPEC.md.

    First-order filters ``T_f dchi/dt + chi = alpha_i``, surfaces ``s_1 = zeta_1 - zeta_d``,
    ``s_i = zeta_i - chi^(i-1)``, one adaptive parameter per step.
    """

    def __init__(self, cfg: ControllerConfig) -> None:
        """Create the controller in its initial state (theta_i = 0)."""
        super().__init__(cfg)
        self.filters = [
            FirstOrderFilter(cfg.dsc_filter_time_constant_s) for _ in range(self.n - 1)
        ]
        self.theta_hat = np.zeros(self.n)
        n = self.n
        self.field_names = (
            _common_fields(n) + tuple(f'theta_hat_{i}' for i in range(1, n + 1)) + ('v',)
        )

    def reset(self) -> None:
        """Return to the initial state."""
        for f in self.filters:
            f.reset()
        self.theta_hat = np.zeros(self.n)
        self.steps = 0

    def step(self, t_s: float, state: Sequence[float] | FloatArray, dt_s: float) -> ControlStep:
        """
        Compute the command at ``t_s`` from the measured ``state``; advance by ``dt_s``.

        :raises ValueError: bad state (wrong length, non-finite); nothing changes.
        :raises ControllerDiverged: non-finite result; nothing changes.
        """
        x = self._check_state(state)
        cfg = self._cfg
        n, g, k, a = self.n, cfg.control_gains_g, cfg.gains_k, cfg.gains_a
        sign = cfg.cross_sign
        zd, dzd = self._reference(t_s)
        ptp = self.rbf.squared_norm(x)
        th = self.theta_hat
        s = np.empty(n)
        chi = np.empty(n)
        dchi = np.empty(n)
        alpha = np.empty(max(n - 1, 1))
        chi_now: list[float] = []
        s[0] = x[0] - zd
        alpha[0] = (-k[0] * s[0] - s[0] + dzd - s[0] * th[0] * ptp / (2.0 * a[0] ** 2)) / g[0]
        v = 0.0
        for i in range(1, n):
            filt = self.filters[i - 1]
            chi_now.append(filt.state_or_initial(float(alpha[i - 1])))
            chi[i] = chi_now[i - 1]
            dchi[i] = filt.rate(chi[i], float(alpha[i - 1]))
            s[i] = x[i] - chi[i]
            common = (
                -k[i] * s[i]
                - s[i]
                + sign * g[i - 1] * s[i - 1]
                + dchi[i]
                - s[i] * th[i] * ptp / (2.0 * a[i] ** 2)
            )
            if i < n - 1:
                alpha[i] = common / g[i]
            else:
                v = common / (g[i] * cfg.hysteresis_gamma)
        v_out, limited = self._finish(v)
        dth = np.array(
            [
                cfg.adaptation_beta * s[i] ** 2 * ptp / (2.0 * a[i] ** 2)
                - cfg.adaptation_rho * th[i]
                for i in range(n)
            ]
        )
        new_th = th + dt_s * dth
        new_chi = [c + dt_s * float(dchi[i + 1]) for i, c in enumerate(chi_now)]
        if not (np.all(np.isfinite(new_th)) and all(math.isfinite(c) for c in new_chi)):
            raise ControllerDiverged(f'controller state became non-finite at t = {t_s!r} s')
        values = (
            (t_s, zd, dzd)
            + tuple(s.tolist())
            + tuple(chi[1:].tolist())
            + tuple(dchi[1:].tolist())
            + tuple(alpha[: n - 1].tolist())
            + tuple(th.tolist())
            + (v_out,)
        )
        self.theta_hat = new_th
        for filt, c in zip(self.filters, new_chi):
            filt.set_state(c)
        self.steps += 1
        return ControlStep(v_out, values, limited)


Controller = CommandFilterController | DSCController


def make_controller(cfg: ControllerConfig) -> Controller:
    """Return the controller selected by ``cfg.method``."""
    if cfg.method == 'command_filter':
        return CommandFilterController(cfg)
    if cfg.method == 'dsc':
        return DSCController(cfg)
    raise ValueError(f'unknown method {cfg.method!r}')
