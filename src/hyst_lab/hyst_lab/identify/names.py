"""
The names identification works with, in a module light enough for the ``hyst`` parser.

``hyst identify --help`` lists them, and every ``hyst`` command builds that parser, so this
module imports nothing heavy (no numba, scipy or matplotlib).
"""

from __future__ import annotations

GRAVITY_TERM = 'gravity_term_n_m'  # m_1 g l [N m], the product the data determine
HYSTERESIS_NAMES = ('hysteresis_m', 'hysteresis_gamma', 'hysteresis_c')
U0_NAME = 'hysteresis_u0'
# The torque that drives the arm fit: the identified hysteresis on the commands, or the effort.
ARM_INPUTS = ('model', 'measured')
# The arm parameters of each plant model, with their units.
ARM_PARAMS: dict[str, tuple[tuple[str, str], ...]] = {
    'single_link_arm': (
        ('inertia_kg_m2', 'kg m^2'),
        (GRAVITY_TERM, 'N m'),
        ('disturbance_amplitude', 'rad/s^2'),
        ('disturbance_frequency_rad_s', 'rad/s'),
    ),
}
ARM_PARAMS['arm_with_motor'] = ARM_PARAMS['single_link_arm'] + (
    ('motor_inductance_h', 'H'),
    ('motor_resistance_ohm', 'ohm'),
    ('motor_back_emf_n_m_s', 'N m s'),
)
