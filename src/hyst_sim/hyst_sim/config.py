"""
Plant-simulator configuration: the node's frozen config, whose fields declare its parameters.

The schema derived from the fields (:data:`PLANT_PARAMS`) declares the ROS 2 parameters and
validates parameter files offline. Defaults live only in ``config/paper.yaml`` (section
``/plant``).
"""

from __future__ import annotations

from hyst_node_common.node_params import (
    DIAGNOSTICS_PERIOD_PARAM,
    QOS_DEPTH_PARAM,
    REALTIME_INPUT_DEPTH_PARAM,
    realtime_loop_params,
)
from hyst_node_common.paramspec import ConfigError, node_config, NodeConfig, param, param_of
from hyst_node_common.timeconv import s_to_ns
from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.plants import (
    ArmWithMotor,
    Disturbance,
    JointEffects,
    PlantModel,
    SensorParams,
    SingleLinkArm,
)

SECTION = '/plant'
MODELS = ('single_link_arm', 'arm_with_motor')
MODES = ('lockstep', 'realtime')
# Drift shapes of the hysteresis constants (hyst_sim.plant.ActuatorParams.drift indexes them).
DRIFT_KINDS = ('none', 'ramp', 'sine')

_LOOP = realtime_loop_params('realtime', 'integrate')


@node_config
class PlantConfig(NodeConfig):
    """Validated plant parameters, one field each (its spec: meaning, unit, range)."""

    SECTION = SECTION

    model: str = param(
        'string',
        'plant model: single_link_arm (paper, n = 2) or arm_with_motor (n = 3)',
        choices=MODELS,
    )
    inertia_kg_m2: float = param('double', 'link moment of inertia M [kg m^2]', '(0, 1e4]')
    link_mass_kg: float = param('double', 'link mass m_1 [kg]', '[0, 1e4]')
    link_length_m: float = param('double', 'link length l [m]', '[0, 1e3]')
    gravity_m_s2: float = param('double', 'gravitational acceleration g [m/s^2]', '[0, 100]')
    motor_inductance_h: float = param(
        'double', 'motor inductance L [H] (arm_with_motor only)', '(0, 1e3]'
    )
    motor_resistance_ohm: float = param(
        'double', 'motor resistance R [ohm] (arm_with_motor only)', '[0, 1e4]'
    )
    motor_back_emf_n_m_s: float = param(
        'double', 'back-EMF coefficient K_b [N m s] (arm_with_motor only)', '[0, 1e4]'
    )
    disturbance_amplitude: float = param(
        'double', 'amplitude of d(t) = A sin(w t) on the acceleration [rad/s^2]', '[-1e4, 1e4]'
    )
    disturbance_frequency_rad_s: float = param('double', 'frequency w of d(t) [rad/s]', '[0, 1e4]')
    hysteresis_m: float = param('double', 'hysteresis constant m of (2.2)', '(0, 1e6]')
    hysteresis_gamma: float = param('double', 'hysteresis slope gamma of (2.2), > c', '(0, 1e6]')
    hysteresis_c: float = param(
        'double', 'hysteresis constant c of (2.2), 0 < c < gamma', '(0, 1e6]'
    )
    hysteresis_u0: float = param('double', 'initial hysteresis output u(0) [N m]', '[-1e6, 1e6]')
    hysteresis_v0: float = param('double', 'initial hysteresis input v(0)', '[-1e6, 1e6]')
    initial_state: tuple[float, ...] = param(
        'double_array',
        'initial state zeta(0): [q rad, dq rad/s (, tau N m)]',
        '[-1e6, 1e6]',
        min_length=2,
    )
    # What a real arm adds (docs/real-arm.md); all off in config/paper.yaml.
    encoder_resolution_rad: float = param(
        'double',
        'effects: the measured q is rounded to a multiple of this encoder step [rad] (0: off)',
        '[0, 1]',
    )
    position_noise_std_rad: float = param(
        'double', 'effects: std of Gaussian noise on the measured q [rad]', '[0, 10]'
    )
    velocity_noise_std_rad_s: float = param(
        'double', 'effects: std of Gaussian noise on the measured dq [rad/s]', '[0, 100]'
    )
    noise_seed: int = param(
        'int', 'effects: seed of the noise (the same seed, the same noise)', f'[0, {2**62}]'
    )
    velocity_from_position: bool = param(
        'bool',
        'effects: measure dq as the backward difference of the measured q through a '
        'first-order filter instead of the true dq',
    )
    velocity_filter_time_constant_s: float = param(
        'double',
        'effects: time constant of the velocity estimate filter [s] (0: the raw difference)',
        '[0, 10]',
    )
    measurement_delay_periods: int = param(
        'int', 'effects: the state is measured this many control periods late', '[0, 1000]'
    )
    actuation_delay_periods: int = param(
        'int', 'effects: a command is applied this many control periods late', '[0, 1000]'
    )
    friction_coulomb_n_m: float = param(
        'double',
        'effects: Coulomb friction F_c of F = F_c tanh(dq / w) + F_v dq at the joint [N m]',
        '[0, 1e4]',
    )
    friction_viscous_n_m_s: float = param(
        'double', 'effects: viscous friction F_v at the joint [N m s]', '[0, 1e4]'
    )
    friction_smoothing_rad_s: float = param(
        'double', 'effects: velocity w of the smooth Coulomb term tanh(dq / w) [rad/s]', '(0, 100]'
    )
    payload_time_s: float = param(
        'double', 'effects: time the payload is picked up [s]', '[0, 1e6]'
    )
    payload_mass_kg: float = param(
        'double',
        'effects: payload point mass at the link tip from payload_time_s on [kg] (0: none)',
        '[0, 1e4]',
    )
    payload_inertia_kg_m2: float = param(
        'double', 'effects: payload inertia about its own centre [kg m^2]', '[0, 1e4]'
    )
    hysteresis_drift: str = param(
        'string',
        'effects: drift of hysteresis m, gamma, c by 1 + a f(t): none, ramp f = min(t / T, 1) '
        'or sine f = sin(2 pi t / T)',
        choices=DRIFT_KINDS,
    )
    hysteresis_drift_fraction: float = param(
        'double', 'effects: relative change a of the hysteresis drift', '[-0.9, 0.9]'
    )
    hysteresis_drift_period_s: float = param(
        'double', 'effects: ramp duration or sine period T of the hysteresis drift [s]', '(0, 1e6]'
    )
    joint_name: str = param('string', 'joint name published in /joint_states')
    physics_substeps: int = param('int', 'RK4 substeps per control period', '[1, 10000]')
    control_period_s: float = param('double', 'control (command hold) period [s]', '[1e-6, 10]')
    mode: str = param(
        'string',
        'lockstep: advance one period per command, publish /clock; '
        'realtime: integrate on a wall-clock timer',
        choices=MODES,
    )
    command_timeout_s: float = param(
        'double',
        'realtime watchdog: hold the last command this long, then command zero [s]',
        '(0, 60]',
    )
    wait_for_subscribers: int = param(
        'int',
        'before the first state, wait until /joint_states has this many matched subscribers',
        '[0, 100]',
    )
    wait_for_clock_subscribers: int = param(
        'int',
        'lockstep: before the first state, wait until /clock has this many matched subscribers '
        '(a node with use_sim_time has one)',
        '[0, 100]',
    )
    qos_depth: int = param_of(QOS_DEPTH_PARAM)
    stop_after_steps: int = param(
        'int',
        'after this many steps publish the final state, wait for its acknowledgement and exit '
        '(0: run until stopped)',
        '[0, 1e12]',
    )
    progress_log_period_s: float = param(
        'double', 'log "sim time t s" every this much simulated time (0: off)', '[0, 1e6]'
    )
    command_limit: float = param(
        'double',
        'commands with |v| above this are rejected (counted, the last valid command held)',
        '(0, 1e6]',
    )
    torque_limit_n_m: float = param(
        'double',
        'commands whose hysteresis output |u| would exceed this are rejected (counted, the last '
        'valid command held) [N m]',
        '(0, 1e9]',
    )
    commander_node: str = param(
        'string',
        'lockstep: fully qualified name of the one node whose commands are applied (e.g. '
        "'/controller'); empty: the publisher of the first valid command after t = 0",
    )
    lockstep_watch_period_s: float = param(
        'double',
        'lockstep: how often the plant checks its peers (matched subscribers and publishers) '
        'while running [s]',
        '(0, 60]',
    )
    lockstep_republish_after_s: float = param(
        'double',
        'lockstep: waiting this long for a command, the plant says so, and if a peer came or '
        'went since the last command it publishes its current state again (a restarted '
        'controller resumes from it) [s]',
        '(0, 3600]',
    )
    realtime_thread: bool = param_of(_LOOP[0])
    realtime_priority: int = param_of(_LOOP[1])
    realtime_lock_memory: bool = param_of(_LOOP[2])
    realtime_max_catchup_steps: int = param(
        'int',
        'realtime: at most this many periods integrated in one tick to catch up with wall time '
        '(the rest on the next ticks; all counted)',
        '[1, 100000]',
    )
    realtime_commander_release_s: float = param(
        'double',
        'realtime: a commander silent this long is released and the next publisher to command '
        'is applied (a restarted controller takes over); longer than command_timeout_s, so '
        'that a short stall of the commander zeroes the drive without handing the arm to '
        'another publisher',
        '(0, 3600]',
    )
    realtime_input_depth: int = param_of(REALTIME_INPUT_DEPTH_PARAM)
    diagnostics_period_s: float = param_of(DIAGNOSTICS_PERIOD_PARAM)

    def check_consistency(self, section: str = SECTION) -> None:
        """Check relations between parameters; raise ConfigError naming them."""
        if not self.hysteresis_gamma > self.hysteresis_c:
            raise self.relation_error(section, 'hysteresis_gamma', 'hysteresis_c', 'gamma > c')
        n = self.build_model().order
        if len(self.initial_state) != n:
            raise ConfigError(
                f'parameter {section}.initial_state = {list(self.initial_state)!r} has '
                f'{len(self.initial_state)} elements; model {self.model!r} has {n} states'
            )
        if abs(self.control_period_ns * 1e-9 - self.control_period_s) > 1e-15:
            raise ConfigError(
                f'parameter {section}.control_period_s = {self.control_period_s!r} is not a '
                'whole number of nanoseconds (ROS time resolution)'
            )

    def check_node(self, use_sim_time: bool, section: str = SECTION) -> None:
        """
        Check what the plant node supports; raise ConfigError naming the parameter.

        The node publishes one joint (position, velocity): order-2 models only. It is the time
        source: ``use_sim_time`` true is accepted in lockstep (ignored) only.
        """
        order = self.build_model().order
        if order != 2:
            raise ConfigError(
                f'parameter {section}.model = {self.model!r} has {order} states; the plant '
                'node publishes one joint (position, velocity) and supports order-2 models only'
            )
        if use_sim_time and self.mode != 'lockstep':
            raise ConfigError(
                f'parameter use_sim_time = True: the plant is the time source; in '
                f'{section}.mode = {self.mode!r} it runs on wall time (set use_sim_time '
                'false for the plant)'
            )

    @property
    def control_period_ns(self) -> int:
        """Return the control period in integer nanoseconds."""
        return s_to_ns(self.control_period_s)

    def build_model(self) -> PlantModel:
        """Return the plant model (with its joint's friction and payload)."""
        dist = Disturbance(self.disturbance_amplitude, self.disturbance_frequency_rad_s)
        fx = JointEffects(
            self.friction_coulomb_n_m,
            self.friction_viscous_n_m_s,
            self.friction_smoothing_rad_s,
            self.payload_time_s,
            self.payload_mass_kg,
            self.payload_inertia_kg_m2,
        )
        arm = (self.inertia_kg_m2, self.link_mass_kg, self.link_length_m, self.gravity_m_s2)
        if self.model == 'single_link_arm':
            return SingleLinkArm(*arm, dist, fx)
        motor = (self.motor_inductance_h, self.motor_resistance_ohm, self.motor_back_emf_n_m_s)
        return ArmWithMotor(*arm, *motor, dist, fx)

    def sensor_params(self) -> SensorParams:
        """Return the measurement's effects."""
        active = (
            self.measurement_delay_periods > 0
            or self.position_noise_std_rad > 0.0
            or self.velocity_noise_std_rad_s > 0.0
            or self.encoder_resolution_rad > 0.0
            or self.velocity_from_position
        )
        return SensorParams(
            active,
            self.measurement_delay_periods,
            self.position_noise_std_rad,
            self.velocity_noise_std_rad_s,
            self.noise_seed,
            self.encoder_resolution_rad,
            self.velocity_from_position,
            self.velocity_filter_time_constant_s,
        )

    def hysteresis_params(self) -> HysteresisParams:
        """Return the hysteresis constants."""
        return HysteresisParams(
            m=self.hysteresis_m,
            gamma=self.hysteresis_gamma,
            c=self.hysteresis_c,
            u0=self.hysteresis_u0,
            v0=self.hysteresis_v0,
        )


# The schema: the fields' specs, in field order.
PLANT_PARAMS = PlantConfig.PARAMS
