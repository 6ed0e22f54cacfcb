"""
Controller configuration: the node's frozen config, whose fields declare its parameters.

The schema derived from the fields (:data:`CONTROLLER_PARAMS`) declares the ROS 2 parameters
and validates parameter files offline; the parameters of the methods' laws are declared in
their records (:mod:`adaptive_ctrl.methods`) and held by :attr:`ControllerConfig.law_params`.
Defaults live in ``config/paper.yaml`` (section ``/controller``), the PID baseline's
(``pid_*``) too: hand-chosen there, tuned in docs/results; a method from another package gives
its own.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from adaptive_ctrl import methods
from adaptive_ctrl.methods import BY_NAME, method_names, word_list
from hyst_node_common.node_params import (
    DIAGNOSTICS_PERIOD_PARAM,
    QOS_DEPTH_PARAM,
    REALTIME_INPUT_DEPTH_PARAM,
    realtime_loop_params,
)
from hyst_node_common.paramspec import (
    ConfigError,
    node_config,
    NodeConfig,
    param,
    param_group,
    param_of,
    param_spec,
    ParamSpec,
    ParamValue,
)
from hyst_node_common.timeconv import s_to_ns

SECTION = '/controller'
METHODS = method_names()
CROSS_TERM_SIGNS = ('corrected', 'paper_printed')
REFERENCE_KINDS = ('sine', 'sum_of_sines', 'step')
STATE_AGE_FROM = ('stamp', 'receipt')
TIME_SOURCES = ('realtime', 'lockstep', 'ros_timer')

_LOOP = realtime_loop_params('real time', 'run the control loop')


def _design_gains(description: str) -> ParamSpec:
    """Return the spec of a live array of positive design constants, one per state."""
    return param_spec('', 'double_array', description, '(0, 1e4]', min_length=2, live=True)


@node_config
class ControllerConfig(NodeConfig):
    """Validated controller parameters, one field each (its spec: meaning, unit, range)."""

    SECTION = SECTION
    GROUP_PARAMS = tuple(spec for m in methods.METHODS for spec in m.params)
    DEFAULTS = {k: v for m in methods.METHODS for k, v in m.defaults.items()}

    method: str = param(
        'string',
        'control method: ' + word_list(f'{m.name} ({m.summary})' for m in BY_NAME.values()),
        choices=METHODS,
    )
    gains_k: tuple[float, ...] = param_of(
        _design_gains('backstepping gains k_i, one per state (n = length)')
    )
    gains_a: tuple[float, ...] = param_of(_design_gains('RBF design constants a_i, one per state'))
    adaptation_rho: float = param(
        'double',
        'sigma-modification rate rho of the adaptive law (3.29) [1/s]',
        '(0, 1e3]',
        live=True,
    )
    adaptation_beta: float = param(
        'double', 'adaptation gain beta of (3.29)', '(0, 1e4]', live=True
    )
    control_gains_g: tuple[float, ...] = param(
        'double_array', 'known plant gains g_i of (2.1), one per state', '(0, 1e6]', min_length=2
    )
    hysteresis_gamma: float = param('double', 'known hysteresis slope gamma of (2.2)', '(0, 1e6]')
    # The parameters of the methods' laws (Method.params), name -> value.
    law_params: Mapping[str, ParamValue] = param_group()
    rbf_grid_min: float = param(
        'double', 'lower edge of the RBF centre grid, every state axis', '[-1e3, 1e3]'
    )
    rbf_grid_max: float = param(
        'double', 'upper edge of the RBF centre grid, every state axis', '[-1e3, 1e3]'
    )
    rbf_points_per_dim: int = param('int', 'RBF centres per state axis (l = points^n)', '[1, 50]')
    rbf_width: float = param('double', 'RBF width eta', '(0, 1e3]')
    cross_term_sign: str = param(
        'string',
        'sign of g_{i-1} e_{i-1} in (3.7)/(3.8): corrected (minus, SPEC.md) or paper_printed '
        '(plus)',
        choices=CROSS_TERM_SIGNS,
    )
    reference_kind: str = param(
        'string',
        'reference trajectory zeta_d: sine, sum_of_sines or step',
        choices=REFERENCE_KINDS,
        live=True,
    )
    reference_amplitudes_rad: tuple[float, ...] = param(
        'double_array', 'sine amplitudes A_j [rad]', '[-10, 10]', min_length=1, live=True
    )
    reference_frequencies_rad_s: tuple[float, ...] = param(
        'double_array', 'sine frequencies w_j [rad/s]', '[0, 1e3]', min_length=1, live=True
    )
    reference_phases_rad: tuple[float, ...] = param(
        'double_array', 'sine phases phi_j [rad]', '[-1e3, 1e3]', min_length=1, live=True
    )
    reference_offset_rad: float = param(
        'double', 'constant offset of zeta_d [rad]', '[-10, 10]', live=True
    )
    reference_step_height_rad: float = param(
        'double', 'step height [rad] (kind step)', '[-10, 10]', live=True
    )
    reference_step_start_s: float = param(
        'double', 'step start time [s] (kind step)', '[0, 1e6]', live=True
    )
    reference_step_rise_s: float = param(
        'double', 'step cosine-ramp duration [s] (kind step)', '(0, 1e3]', live=True
    )
    control_period_s: float = param(
        'double', "control period [s]: the same value as the plant's control_period_s", '[1e-5, 1]'
    )
    output_limit: float = param(
        'double', 'symmetric limit on the command v; 0 disables it', '[0, 1e6]'
    )
    joint_name: str = param('string', 'name of the controlled joint in /joint_states')
    state_timeout_s: float = param(
        'double', 'state older than this gives the safe command [s]', '(0, 60]'
    )
    time_source: str = param(
        'string',
        'what drives the control law: realtime (a loop on wall time, use_sim_time false), '
        "lockstep (the project's lockstep plant: one step per new joint-state stamp, "
        'use_sim_time true), ros_timer (a ROS timer at control_period_s on the node clock: with '
        'use_sim_time the /clock of an external simulator or a bag, the newest state and the '
        'true elapsed time)',
        choices=TIME_SOURCES,
    )
    state_age_from: str = param(
        'string',
        "real time: a state's age is this node's ROS time minus its header stamp (stamp: "
        "states held up longer than state_timeout_s are not used; needs the hosts' clocks "
        'synchronized) or the time since it arrived (receipt)',
        choices=STATE_AGE_FROM,
    )
    lockstep_state_timeout_s: float = param(
        'double',
        'lockstep: no new state for this long of wall time after a step, the controller says '
        'so (the plant stopped, finished or was killed; it commands nothing until a new state '
        'comes, and says when one does) [s]',
        '(0, 3600]',
    )
    safe_command: float = param(
        'double', 'command v published while the state is stale or invalid', '[-1e6, 1e6]'
    )
    wait_for_subscribers: int = param(
        'int',
        'before the first step, wait until /effort_controller/commands has this many matched '
        'subscribers',
        '[0, 100]',
    )
    wait_for_state_subscribers: int = param(
        'int',
        'before the first step, wait until ~/controller_state has this many matched subscribers',
        '[0, 100]',
    )
    qos_depth: int = param_of(QOS_DEPTH_PARAM)
    command_limit: float = param(
        'double',
        'largest |v| that leaves the node; a control result beyond it is clipped to it '
        '(saturated: counted, flagged in ~/controller_state), the adaptive law goes on',
        '(0, 1e6]',
    )
    reset_stop_count: int = param(
        'int',
        'this many adaptive-state resets (non-finite or beyond internal_state_limit) within 1 s '
        'stop control: the safe command from then on, and an error (0: never stop)',
        '[0, 1e6]',
    )
    state_position_limit_rad: float = param(
        'double',
        'joint states with |position| above this are rejected (counted) [rad]',
        '(0, 1e6]',
    )
    state_velocity_limit_rad_s: float = param(
        'double',
        'joint states with |velocity| above this are rejected (counted) [rad/s]',
        '(0, 1e6]',
    )
    state_max_jump_rad: float = param(
        'double',
        'a joint state whose position differs from the last accepted one by more than this is '
        'rejected (counted), unless the one before was such a jump and this one is within the '
        'limit of it (a new level) [rad]',
        '(0, 1e6]',
    )
    internal_state_limit: float = param(
        'double',
        'if any controller signal (filters, compensation, theta_hat, ...) leaves +-this or is '
        'non-finite, the adaptive state is reset',
        '(0, 1e12]',
    )
    realtime_thread: bool = param_of(_LOOP[0])
    realtime_priority: int = param_of(_LOOP[1])
    realtime_lock_memory: bool = param_of(_LOOP[2])
    realtime_input_depth: int = param_of(REALTIME_INPUT_DEPTH_PARAM)
    diagnostics_period_s: float = param_of(DIAGNOSTICS_PERIOD_PARAM)

    def check_consistency(self, section: str = SECTION) -> None:
        """Check the relations between parameters; raise ConfigError naming them."""
        n = self.order
        self._check_lengths(
            section, 'gains_k', ('gains_a', 'control_gains_g'), ': both need one per state'
        )
        if not self.rbf_grid_max > self.rbf_grid_min:
            need = 'rbf_grid_max > rbf_grid_min'
            raise self.relation_error(section, 'rbf_grid_min', 'rbf_grid_max', need)
        terms = ('reference_frequencies_rad_s', 'reference_phases_rad')
        self._check_lengths(section, 'reference_amplitudes_rad', terms)
        n_terms = len(self.reference_amplitudes_rad)
        if self.reference_kind == 'sine' and n_terms != 1:
            raise ConfigError(
                f"parameter {section}.reference_kind = 'sine' takes one term but "
                f'{section}.reference_amplitudes_rad has {n_terms}; use sum_of_sines'
            )
        rates = {'gains_k': max(self.gains_k) + 1.0}
        for m in methods.METHODS:
            rates |= {name: self.number(name) for name in m.stiff_rates}
            rates |= {name: 1.0 / self.number(name) for name in m.stiff_time_constants}
        worst = max(rates, key=rates.__getitem__)
        stiff = rates[worst]
        if stiff * self.control_period_s > 0.5:
            value = self.value(worst) if worst != 'gains_k' else max(self.gains_k)
            raise ConfigError(
                f'controller states are integrated once per period (forward Euler): '
                f'{section}.control_period_s = {self.control_period_s!r} is too long for '
                f'{section}.{worst} = {value!r} (need period <= {0.5 / stiff:.6g} s)'
            )
        if abs(self.safe_command) > self.command_limit:
            need = '|safe_command| <= command_limit'
            raise self.relation_error(section, 'safe_command', 'command_limit', need)
        if self.output_limit > self.command_limit:
            need = 'output_limit <= command_limit (0 disables output_limit)'
            raise self.relation_error(section, 'output_limit', 'command_limit', need)
        if self.rbf_points_per_dim**n > 100000:
            raise ConfigError(
                f'parameter {section}.rbf_points_per_dim = {self.rbf_points_per_dim} gives '
                f'{self.rbf_points_per_dim**n} RBF nodes for n = {n}; at most 100000'
            )

    def _check_lengths(
        self, section: str, ref: str, names: tuple[str, ...], why: str = ''
    ) -> None:
        """Raise ConfigError if an array of ``names`` has not the length of ``ref``."""
        want = len(getattr(self, ref))
        for name in names:
            have = len(getattr(self, name))
            if have != want:
                raise ConfigError(
                    f'parameter {section}.{name} has {have} elements but {section}.{ref} has '
                    f'{want}{why}'
                )

    def check_node(self, use_sim_time: bool, section: str = SECTION) -> None:
        """
        Check what the controller node supports; raise ConfigError naming the parameter.

        The node reads one joint (position, velocity): order 2 only. ``time_source`` lockstep
        needs ``use_sim_time`` true, realtime (wall time) needs it false.
        """
        if self.order != 2:
            raise ConfigError(
                f'parameter {section}.gains_k has {self.order} elements; the controller '
                'node reads one joint (position, velocity) and supports order 2 only'
            )
        if self.time_source == 'lockstep' and not use_sim_time:
            raise ConfigError(
                f"parameter {section}.time_source = 'lockstep' is the project's lockstep "
                'protocol (one step per new joint-state stamp, which is the time): it needs '
                'use_sim_time true'
            )
        if self.time_source == 'realtime' and use_sim_time:
            raise ConfigError(
                f"parameter use_sim_time = True with {section}.time_source = 'realtime' (wall "
                "time): choose time_source 'ros_timer' for a /clock that an external simulator "
                "or a bag publishes, or 'lockstep' for the project's lockstep plant"
            )

    def check_live_change(self, new: ControllerConfig) -> None:
        """
        Check that a running controller may switch from this config to ``new``.

        Only the live parameters (gains k_i, a_i, rho, beta, reference) may differ, and the
        order n stays.
        :raises ValueError: if a read-only parameter differs or ``gains_k`` changes length.
        """
        old_params, new_params = self.to_params(), new.to_params()
        fixed = [k for k in old_params if k not in LIVE_PARAMS and old_params[k] != new_params[k]]
        if fixed:
            raise ValueError(f'parameter {fixed[0]} cannot change while running')
        if len(new.gains_k) != self.order:
            raise ValueError(f'gains_k must keep {self.order} elements, got {len(new.gains_k)}')

    @property
    def order(self) -> int:
        """Return the plant order n (number of states)."""
        return len(self.gains_k)

    @property
    def control_rate_hz(self) -> float:
        """Return the control rate 1 / control_period_s [Hz]."""
        return 1.0 / self.control_period_s

    @property
    def control_period_ns(self) -> int:
        """Return the control period in integer nanoseconds (ROS time resolution)."""
        return s_to_ns(self.control_period_s)

    @property
    def state_timeout_ns(self) -> int:
        """Return the state timeout in integer nanoseconds."""
        return s_to_ns(self.state_timeout_s)

    @property
    def cross_sign(self) -> float:
        """Return the sign of ``g_{i-1} e_{i-1}`` in (3.7)/(3.8): -1 corrected, +1 printed."""
        return -1.0 if self.cross_term_sign == 'corrected' else 1.0


# The schema: the fields' specs, in field order.
CONTROLLER_PARAMS = ControllerConfig.PARAMS
LIVE_PARAMS = frozenset(s.name for s in CONTROLLER_PARAMS if not s.read_only)


def refused_live_change(
    changes: Mapping[str, object], current: Callable[[], ControllerConfig], section: str = SECTION
) -> str | None:
    """
    Return why a running controller refuses a set of parameter ``changes``, or None.

    Only the live parameters may change, and the set is validated as a whole against the
    ``current()`` config (range, finite, consistency); nothing is changed here.
    """
    others = [name for name in changes if name not in LIVE_PARAMS]
    if others:
        return f'parameter {others[0]} cannot change while running'
    if not changes:
        return None
    try:
        current().replace(changes, section)
    except ConfigError as exc:
        return str(exc)
    return None
