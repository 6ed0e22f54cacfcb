"""Plant models of the class (2.1), RK4 and the zero-order-hold simulator."""

from __future__ import annotations

import math

import numpy as np
from oracle.plants import derivative, PlantSimulator, rk4_step
import pytest

from hyst_sim.hysteresis import HysteresisParams
from hyst_sim.models.backlash import backlash_map, BacklashHysteresis
from hyst_sim.plants import (
    ArmWithMotor,
    Disturbance,
    IntegratorChain,
    LinearActuator,
    SingleLinkArm,
)

NO_DISTURBANCE = Disturbance(amplitude=0.0, frequency_rad_s=1.0)


def integrate(model, x0, u: float, h: float, steps: int, t0: float = 0.0) -> np.ndarray:
    """Return the (steps + 1, n) RK4 trajectory with u held."""
    x = np.asarray(x0, dtype=np.float64)
    out = [x]
    for j in range(steps):
        x = rk4_step(model, t0 + j * h, x, u, h)
        out.append(x)
    return np.array(out)


def test_small_angle_period_of_unforced_arm() -> None:
    arm = SingleLinkArm(disturbance=NO_DISTURBANCE)
    period = (
        2.0
        * math.pi
        * math.sqrt(
            2.0 * arm.inertia_kg_m2 / (arm.link_mass_kg * arm.gravity_m_s2 * arm.link_length_m)
        )
    )
    assert period == pytest.approx(2.0070899, rel=1e-7)  # paper constants: 2 pi sqrt(1/9.8)
    h = 5e-3
    traj = integrate(arm, (1e-3, 0.0), 0.0, h, 2000)  # 10 s, amplitude 1 mrad
    q = traj[:, 0]
    idx = np.nonzero(np.sign(q[:-1]) != np.sign(q[1:]))[0]
    crossings = (idx - q[idx] / (q[idx + 1] - q[idx])) * h  # linear interpolation
    assert len(crossings) >= 8
    measured = 2.0 * (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    assert measured == pytest.approx(period, rel=1e-4)
    # First crossing at a quarter period (released at rest).
    assert crossings[0] == pytest.approx(period / 4.0, rel=1e-4)


def test_energy_conserved_without_input_or_disturbance() -> None:
    arm = SingleLinkArm(disturbance=NO_DISTURBANCE)
    traj = integrate(arm, (1.0, 0.5), 0.0, 5e-3, 2000)  # 10 s, large swing (nonlinear)
    energy = np.array([arm.energy_j(x) for x in traj])
    scale = abs(energy[0])
    assert np.abs(energy - energy[0]).max() <= 1e-8 * scale
    # The energy is the right function: 1/2 M dq^2 - 1/2 m g l cos q.
    assert arm.energy_j(np.array([0.0, 2.0])) == pytest.approx(0.5 * 0.5 * 4.0 - 0.5 * 9.8)
    # With a disturbance the energy is not conserved (the test could fail).
    forced = SingleLinkArm()
    traj_f = integrate(forced, (1.0, 0.5), 0.0, 5e-3, 400)
    assert abs(forced.energy_j(traj_f[-1]) - forced.energy_j(traj_f[0])) > 1e-3


def test_rk4_convergence_order_is_four() -> None:
    arm = SingleLinkArm()  # nonlinear, time-varying (disturbance sin t), constant input
    t_end, u = 2.0, 0.3
    ref = integrate(arm, (1.0, 0.0), u, 1e-3, 2000)[-1]
    hs = (0.05, 0.025, 0.0125)
    errors = [
        np.abs(integrate(arm, (1.0, 0.0), u, h, int(round(t_end / h)))[-1] - ref).max() for h in hs
    ]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(len(hs) - 1)]
    for order in orders:
        assert 3.7 <= order <= 4.3, orders


def test_simulator_zoh_constant_input_is_exact_on_integrator_chain() -> None:
    """RK4 is exact for polynomial solutions: x2 = x2_0 + g2 u t, x1 quadratic."""
    g1, g2, gamma, v = 1.5, 2.0, 4.125, 0.8
    sim = PlantSimulator(IntegratorChain((g1, g2)), LinearActuator(gamma), (0.2, -0.3), 7)
    dt, t = 0.01, 0.0
    for _ in range(50):
        u = sim.step(v, t, dt)
        t += dt
        assert u == gamma * v
    u = gamma * v
    x1 = 0.2 + g1 * (-0.3) * t + 0.5 * g1 * g2 * u * t * t
    x2 = -0.3 + g2 * u * t
    np.testing.assert_allclose(sim.state, [x1, x2], rtol=0, atol=1e-12)


def test_simulator_matches_manual_substeps_and_passes_time() -> None:
    """ZOH: the actuator is applied once at t_s, then `substeps` RK4 steps from t_s."""
    arm = SingleLinkArm()  # time-dependent disturbance checks the substep times
    hp = HysteresisParams(1.0, 4.125, 0.432)
    sim = PlantSimulator(arm, BacklashHysteresis(hp), (0.5, 0.0), 10)
    x = np.array([0.5, 0.0])
    u_ref, v_prev = 0.0, 0.0
    t0, dt = 3.0, 1e-3
    for k, v in enumerate((0.5, 0.9, 0.9, -0.2)):
        t_s = t0 + k * dt
        u = sim.step(v, t_s, dt)
        u_ref = backlash_map(hp, u_ref, v_prev, v)
        v_prev = v
        assert u == u_ref
        for j in range(10):
            x = rk4_step(arm, t_s + j * dt / 10, x, u_ref, dt / 10)
        np.testing.assert_array_equal(sim.state, x)
    # A held command leaves the hysteresis output where it is.
    assert sim.step(-0.2, t0 + 4 * dt, dt) == u_ref
    assert sim.u == u_ref
    # The state property is a copy.
    s = sim.state
    s[0] = 99.0
    assert sim.state[0] != 99.0
    sim.reset()
    np.testing.assert_array_equal(sim.state, [0.5, 0.0])
    assert sim.u == 0.0


def test_arm_derivative_hand_formula() -> None:
    arm = SingleLinkArm(inertia_kg_m2=0.5, disturbance=Disturbance(2.0, 3.0))
    t, q, dq, u = 0.7, 0.4, -1.1, 1.3
    d = derivative(arm, t, np.array([q, dq]), u)
    expected = u / 0.5 - (1.0 * 9.8 * 1.0 / (2 * 0.5)) * math.sin(q) + 2.0 * math.sin(3.0 * t)
    np.testing.assert_allclose(d, [dq, expected], rtol=1e-15)
    assert arm.control_gains == (1.0, 2.0)
    assert arm.order == 2
    assert arm.gravity_coefficient == pytest.approx(9.8)


def test_arm_with_motor_derivative_hand_formula() -> None:
    m = ArmWithMotor(
        inertia_kg_m2=0.4,
        link_mass_kg=1.2,
        link_length_m=0.9,
        gravity_m_s2=9.8,
        inductance_h=0.25,
        resistance_ohm=1.5,
        back_emf_n_m_s=0.3,
        disturbance=Disturbance(0.5, 2.0),
    )
    t, q, dq, tau, u = 1.1, -0.3, 0.8, 2.5, -1.7
    d = derivative(m, t, np.array([q, dq, tau]), u)
    ddq = tau / 0.4 - (1.2 * 9.8 * 0.9 / (2 * 0.4)) * math.sin(q) + 0.5 * math.sin(2.0 * t)
    dtau = (-1.5 * tau - 0.3 * dq + u) / 0.25
    np.testing.assert_allclose(d, [dq, ddq, dtau], rtol=1e-14)
    assert m.order == 3
    assert m.control_gains == pytest.approx((1.0, 1 / 0.4, 1 / 0.25))
    # g_3 is the input gain: d(dtau)/du = 1/L.
    d2 = derivative(m, t, np.array([q, dq, tau]), u + 1.0)
    assert d2[2] - d[2] == pytest.approx(1 / 0.25)


def test_integrator_chain_derivative_hand_formula() -> None:
    chain = IntegratorChain((1.0, 2.0, 3.0, 0.5))
    d = derivative(chain, 0.0, np.array([9.0, 1.0, -2.0, 4.0]), 6.0)
    np.testing.assert_array_equal(d, [1.0 * 1.0, 2.0 * -2.0, 3.0 * 4.0, 0.5 * 6.0])
    assert chain.order == 4
    assert chain.control_gains == (1.0, 2.0, 3.0, 0.5)


def test_linear_actuator() -> None:
    act = LinearActuator(4.125)
    assert act.u == 0.0
    assert act.apply(2.0) == 8.25
    assert act.u == 8.25
    with pytest.raises(ValueError, match='finite'):
        act.apply(math.nan)
    assert act.u == 8.25
    act.reset()
    assert act.u == 0.0


@pytest.mark.parametrize(
    'state, substeps, match',
    [
        ((0.5,), 10, 'entries'),
        ((0.5, 0.0, 0.0), 10, 'entries'),
        ((math.nan, 0.0), 10, 'finite'),
        ((0.5, math.inf), 10, 'finite'),
        ((0.5, 0.0), 0, 'substeps'),
    ],
)
def test_simulator_rejects_bad_construction(state, substeps: int, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PlantSimulator(SingleLinkArm(), LinearActuator(1.0), state, substeps)


@pytest.mark.parametrize(
    'v, dt', [(math.nan, 1e-3), (math.inf, 1e-3), (0.1, 0.0), (0.1, -1e-3), (0.1, math.nan)]
)
def test_simulator_step_rejects_bad_input_and_keeps_state(v: float, dt: float) -> None:
    sim = PlantSimulator(
        SingleLinkArm(), BacklashHysteresis(HysteresisParams(1.0, 4.125, 0.432)), (0.5, 0.0), 10
    )
    sim.step(0.3, 0.0, 1e-3)
    before, u_before = sim.state, sim.u
    with pytest.raises(ValueError):
        sim.step(v, 1e-3, dt)
    np.testing.assert_array_equal(sim.state, before)
    assert sim.u == u_before
