"""
Plant-simulator configuration: the parameter schema of the plant node and its frozen config.

The schema (:data:`PLANT_PARAMS`) is the one list of the plant's parameters, used to declare
ROS 2 parameters and to validate parameter files offline. Defaults live only in
``config/paper.yaml`` (section ``/plant``).
"""

from __future__ import annotations

from dataclasses import dataclass

from hyst_node_common.node_params import (
    DIAGNOSTICS_PERIOD_PARAM,
    QOS_DEPTH_PARAM,
    REALTIME_INPUT_DEPTH_PARAM,
    realtime_loop_params,
)
from hyst_node_common.paramspec import ConfigError, NodeConfig, ParamSpec
from hyst_node_common.timeconv import s_to_ns
from hyst_sim.hysteresis import BacklashHysteresis, HysteresisParams
from hyst_sim.plants import ArmWithMotor, Disturbance, PlantModel, PlantSimulator, SingleLinkArm

SECTION = '/plant'
MODELS = ('single_link_arm', 'arm_with_motor')
MODES = ('lockstep', 'realtime')

_P = ParamSpec
PLANT_PARAMS: tuple[ParamSpec, ...] = (
    _P(
        'model',
        'string',
        'plant model: single_link_arm (paper, n = 2) or arm_with_motor (n = 3)',
        choices=MODELS,
    ),
    _P(
        'inertia_kg_m2',
        'double',
        'link moment of inertia M [kg m^2]',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1e4,
    ),
    _P('link_mass_kg', 'double', 'link mass m_1 [kg]', minimum=0.0, maximum=1e4),
    _P('link_length_m', 'double', 'link length l [m]', minimum=0.0, maximum=1e3),
    _P(
        'gravity_m_s2',
        'double',
        'gravitational acceleration g [m/s^2]',
        minimum=0.0,
        maximum=100.0,
    ),
    _P(
        'motor_inductance_h',
        'double',
        'motor inductance L [H] (arm_with_motor only)',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1e3,
    ),
    _P(
        'motor_resistance_ohm',
        'double',
        'motor resistance R [ohm] (arm_with_motor only)',
        minimum=0.0,
        maximum=1e4,
    ),
    _P(
        'motor_back_emf_n_m_s',
        'double',
        'back-EMF coefficient K_b [N m s] (arm_with_motor only)',
        minimum=0.0,
        maximum=1e4,
    ),
    _P(
        'disturbance_amplitude',
        'double',
        'amplitude of d(t) = A sin(w t) on the acceleration [rad/s^2]',
        minimum=-1e4,
        maximum=1e4,
    ),
    _P(
        'disturbance_frequency_rad_s',
        'double',
        'frequency w of d(t) [rad/s]',
        minimum=0.0,
        maximum=1e4,
    ),
    _P(
        'hysteresis_m',
        'double',
        'hysteresis constant m of (2.2)',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1e6,
    ),
    _P(
        'hysteresis_gamma',
        'double',
        'hysteresis slope gamma of (2.2), > c',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1e6,
    ),
    _P(
        'hysteresis_c',
        'double',
        'hysteresis constant c of (2.2), 0 < c < gamma',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1e6,
    ),
    _P(
        'hysteresis_u0',
        'double',
        'initial hysteresis output u(0) [N m]',
        minimum=-1e6,
        maximum=1e6,
    ),
    _P('hysteresis_v0', 'double', 'initial hysteresis input v(0)', minimum=-1e6, maximum=1e6),
    _P(
        'initial_state',
        'double_array',
        'initial state zeta(0): [q rad, dq rad/s (, tau N m)]',
        minimum=-1e6,
        maximum=1e6,
        min_length=2,
    ),
    _P('joint_name', 'string', 'joint name published in /joint_states'),
    _P('physics_substeps', 'int', 'RK4 substeps per control period', minimum=1, maximum=10000),
    _P(
        'control_period_s',
        'double',
        'control (command hold) period [s]',
        minimum=1e-6,
        maximum=10.0,
    ),
    _P(
        'mode',
        'string',
        'lockstep: advance one period per command, publish /clock; '
        'realtime: integrate on a wall-clock timer',
        choices=MODES,
    ),
    _P(
        'command_timeout_s',
        'double',
        'realtime watchdog: hold the last command this long, then command zero [s]',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=60.0,
    ),
    _P(
        'wait_for_subscribers',
        'int',
        'before the first state, wait until /joint_states has this many matched subscribers',
        minimum=0,
        maximum=100,
    ),
    _P(
        'wait_for_clock_subscribers',
        'int',
        'lockstep: before the first state, wait until '
        '/clock has this many matched subscribers (a node with use_sim_time has one)',
        minimum=0,
        maximum=100,
    ),
    QOS_DEPTH_PARAM,
    _P(
        'stop_after_steps',
        'int',
        'after this many steps publish the final state, wait for '
        'its acknowledgement and exit (0: run until stopped)',
        minimum=0,
        maximum=10**12,
    ),
    _P(
        'progress_log_period_s',
        'double',
        'log "sim time t s" every this much simulated time (0: off)',
        minimum=0.0,
        maximum=1e6,
    ),
    _P(
        'command_limit',
        'double',
        'commands with |v| above this are rejected (counted, the last valid command held)',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1e6,
    ),
    _P(
        'torque_limit_n_m',
        'double',
        'commands whose hysteresis output |u| would exceed this are '
        'rejected (counted, the last valid command held) [N m]',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1e9,
    ),
    _P(
        'commander_node',
        'string',
        'lockstep: fully qualified name of the one node whose '
        "commands are applied (e.g. '/controller'); empty: the publisher of the first valid "
        'command after t = 0',
    ),
    _P(
        'lockstep_watch_period_s',
        'double',
        'lockstep: how often the plant checks its peers '
        '(matched subscribers and publishers) while running [s]',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=60.0,
    ),
    _P(
        'lockstep_republish_after_s',
        'double',
        'lockstep: waiting this long for a command, the '
        'plant says so, and if a peer came or went since the last command it publishes its '
        'current state again (a restarted controller resumes from it) [s]',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=3600.0,
    ),
    *realtime_loop_params('realtime', 'integrate'),
    _P(
        'realtime_max_catchup_steps',
        'int',
        'realtime: at most this many periods integrated in '
        'one tick to catch up with wall time (the rest on the next ticks; all counted)',
        minimum=1,
        maximum=100000,
    ),
    _P(
        'realtime_commander_release_s',
        'double',
        'realtime: a commander silent this long is released and the next publisher to command '
        'is applied (a restarted controller takes over); longer than command_timeout_s, so '
        'that a short stall of the commander zeroes the drive without handing the arm to '
        'another publisher',
        minimum=0.0,
        exclusive_minimum=True,
        maximum=3600.0,
    ),
    REALTIME_INPUT_DEPTH_PARAM,
    DIAGNOSTICS_PERIOD_PARAM,
)


@dataclass(frozen=True)
class PlantConfig(NodeConfig):
    """Validated plant parameters (see :data:`PLANT_PARAMS` for meanings)."""

    PARAMS = PLANT_PARAMS
    SECTION = SECTION

    model: str
    inertia_kg_m2: float
    link_mass_kg: float
    link_length_m: float
    gravity_m_s2: float
    motor_inductance_h: float
    motor_resistance_ohm: float
    motor_back_emf_n_m_s: float
    disturbance_amplitude: float
    disturbance_frequency_rad_s: float
    hysteresis_m: float
    hysteresis_gamma: float
    hysteresis_c: float
    hysteresis_u0: float
    hysteresis_v0: float
    initial_state: tuple[float, ...]
    joint_name: str
    physics_substeps: int
    control_period_s: float
    mode: str
    command_timeout_s: float
    wait_for_subscribers: int
    wait_for_clock_subscribers: int
    qos_depth: int
    stop_after_steps: int
    progress_log_period_s: float
    command_limit: float
    torque_limit_n_m: float
    commander_node: str
    lockstep_watch_period_s: float
    lockstep_republish_after_s: float
    realtime_thread: bool
    realtime_priority: int
    realtime_lock_memory: bool
    realtime_max_catchup_steps: int
    realtime_commander_release_s: float
    realtime_input_depth: int
    diagnostics_period_s: float

    def check_consistency(self, section: str = SECTION) -> None:
        """Check relations between parameters; raise ConfigError naming them."""
        if not self.hysteresis_gamma > self.hysteresis_c:
            raise ConfigError(
                f'parameters {section}.hysteresis_gamma = {self.hysteresis_gamma!r} and '
                f'{section}.hysteresis_c = {self.hysteresis_c!r}: need gamma > c'
            )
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
        """Return the plant model."""
        dist = Disturbance(self.disturbance_amplitude, self.disturbance_frequency_rad_s)
        if self.model == 'single_link_arm':
            return SingleLinkArm(
                self.inertia_kg_m2, self.link_mass_kg, self.link_length_m, self.gravity_m_s2, dist
            )
        return ArmWithMotor(
            self.inertia_kg_m2,
            self.link_mass_kg,
            self.link_length_m,
            self.gravity_m_s2,
            self.motor_inductance_h,
            self.motor_resistance_ohm,
            self.motor_back_emf_n_m_s,
            dist,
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

    def build_simulator(self) -> PlantSimulator:
        """Return a plant simulator (model + hysteresis) in its initial state."""
        return PlantSimulator(
            self.build_model(),
            BacklashHysteresis(self.hysteresis_params()),
            self.initial_state,
            self.physics_substeps,
        )
