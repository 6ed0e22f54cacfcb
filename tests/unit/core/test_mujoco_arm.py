"""
The arm models of hyst_sim.plants against MuJoCo, an independent physics engine (issue 23).

MuJoCo gets one hinge joint and one link body with the paper's values (``config/paper.yaml``):
mass m_1 with its centre of mass at l / 2 from the hinge, and a rotational inertia about the
centre of mass of ``M - m_1 (l / 2)^2``, so that the inertia about the hinge is exactly M. Its
gravity torque is then MuJoCo's own, computed from the body's mass and pose
(``1/2 m_1 g l sin q`` only if the model here is right). Damping, armature, friction loss,
stiffness, joint limits and contacts are all zero or off: the plant models have none of them.

Both sides integrate with classical RK4 at the plant's own step (``control_period_s /
physics_substeps``), the torque held over each control period, the disturbance d(t) off and no
hysteresis (a linear actuator of slope 1: u = v). MuJoCo holds ``ctrl`` fixed through the four
stages of its RK4 step (every stage recomputes the actuator force from the same ``ctrl``), as
the plant's zero-order hold holds u through its substeps, so the two integrate the same ODE
with the same scheme and differ only by rounding: MuJoCo's gravity torque comes from spatial
algebra (the link's pose from a quaternion), its RK4 combines the stages with the weights
1/6, 1/3 instead of h/6 (k1 + 2 k2 + 2 k3 + k4). Measured on the 5 s runs below: at most
7.1e-15 rad in q and 8.9e-15 rad/s in dq for single_link_arm (q reaches 15 rad, whose ulp is
1.8e-15), 1.8e-15 rad, 1.8e-15 rad/s and 8.9e-16 N m in tau for arm_with_motor.

The readable :class:`~hyst_sim.plants.PlantSimulator` is stepped (the oracle; the compiled
:class:`~hyst_sim.plant_kernel.Plant` gives the same floats, ``test_kernel.py``). The
``arm_with_motor`` model maps onto MuJoCo only without its back-EMF: its motor torque tau
with ``dtau/dt = (u - R tau) / L`` is MuJoCo's first-order filter actuator (time constant
L / R, ctrl = u / R), but the back-EMF term ``-K_b dq / L`` of the same equation couples the
joint velocity into the actuator state, which no MuJoCo actuator dynamics (short of a
user callback, that is this equation written again here) does. So that model is checked with
K_b = 0, and the back-EMF term is not checked against MuJoCo.
"""

from __future__ import annotations

from functools import cache
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from oracle.plants import PlantSimulator
import pytest

from hyst_node_common.param_file import default_param_file, load_param_file, node_section
from hyst_sim.config import PlantConfig
from hyst_sim.plant import new_state, plant_params, plant_step, work_size
from hyst_sim.plants import ArmWithMotor, LinearActuator, SingleLinkArm

mujoco: Any = pytest.importorskip(
    'mujoco',
    reason='mujoco (a development-only pin of requirements/dev.in) is not installed',
)

# Agreement asked of q [rad], dq [rad/s] and tau [N m] at every control period: about 100 times
# the largest deviation measured (rounding only, see above). A modelling difference is far
# larger: MuJoCo's arm with a 1 % larger inertia deviates by 0.2 rad and 0.27 rad/s
# (test_a_one_percent_inertia_error_shows).
TOLERANCE = 1e-12
T_END_S = 5.0


def paper(**changes: object) -> PlantConfig:
    """Return the plant config of config/paper.yaml with ``changes``, disturbance off."""
    cfg = PlantConfig.from_params(
        node_section(load_param_file(Path(default_param_file())), '/plant')
    )
    return cfg.replace({'disturbance_amplitude': 0.0, **changes})


def torque(t_s: float) -> float:
    """
    Return the test torque [N m]: three sines and two steps.

    Against a peak gravity torque of 4.9 N m: large swings, then full turns (q to 15 rad).
    """
    return (
        3.0 * math.sin(1.3 * t_s)
        + 2.0 * math.sin(4.1 * t_s + 0.5)
        + 1.5 * math.sin(9.7 * t_s)
        + (4.0 if t_s >= 1.5 else 0.0)
        + (-7.0 if t_s >= 3.0 else 0.0)
    )


def mjcf(
    arm: SingleLinkArm | ArmWithMotor, h_s: float, inertia_scale: float = 1.0, damping: float = 0.0
) -> str:
    """
    Return the MJCF of the arm: a hinge about y, the link hanging along -z at q = 0.

    The body's rotational inertia about its centre of mass is ``M - m_1 (l / 2)^2``, so that
    the inertia about the hinge is M (times ``inertia_scale``). For :class:`ArmWithMotor` the
    actuator is a first-order filter (time constant L / R) whose state is tau.
    """
    r = 0.5 * arm.link_length_m
    i_com = arm.inertia_kg_m2 * inertia_scale - arm.link_mass_kg * r * r
    if isinstance(arm, ArmWithMotor):
        time_constant_s = arm.inductance_h / arm.resistance_ohm
        actuator = (
            '<general name="drive" joint="hinge" gear="1" ctrllimited="false" '
            f'actlimited="false" dyntype="filter" dynprm="{time_constant_s!r}" '
            'gaintype="fixed" gainprm="1" biastype="none"/>'
        )
    else:
        actuator = '<motor name="drive" joint="hinge" gear="1" ctrllimited="false"/>'
    return f"""
<mujoco model="single_link_arm">
  <option timestep="{h_s!r}" integrator="RK4" gravity="0 0 {-arm.gravity_m_s2!r}">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="link">
      <joint name="hinge" type="hinge" axis="0 1 0" limited="false" damping="{damping!r}"
             armature="0" frictionloss="0" stiffness="0"/>
      <inertial pos="0 0 {-r!r}" mass="{arm.link_mass_kg!r}"
                diaginertia="{i_com!r} {i_com!r} {i_com!r}"/>
    </body>
  </worldbody>
  <actuator>{actuator}</actuator>
</mujoco>
"""


@cache
def project_run(cfg: PlantConfig) -> npt.NDArray[np.float64]:
    """Return the plant's state at every control period (rows), the test torque applied."""
    sim = PlantSimulator(
        cfg.build_model(), LinearActuator(1.0), cfg.initial_state, cfg.physics_substeps
    )
    steps = round(T_END_S / cfg.control_period_s)
    out = np.empty((steps + 1, len(cfg.initial_state)))
    out[0] = sim.state
    for k in range(steps):
        t_s = k * cfg.control_period_s
        sim.step(torque(t_s), t_s, cfg.control_period_s)
        out[k + 1] = sim.state
    out.flags.writeable = False  # cached: shared by the tests
    return out


def mujoco_model(cfg: PlantConfig, inertia_scale: float = 1.0) -> Any:
    """Return the MuJoCo model of the plant config's arm at the plant's integrator step."""
    arm = cfg.build_model()
    assert isinstance(arm, SingleLinkArm | ArmWithMotor)
    return mujoco.MjModel.from_xml_string(
        mjcf(arm, cfg.control_period_s / cfg.physics_substeps, inertia_scale)
    )


def mujoco_run(cfg: PlantConfig, model: Any) -> npt.NDArray[np.float64]:
    """Return MuJoCo's (q, dq[, tau]) at every control period, the test torque applied."""
    data = mujoco.MjData(model)
    motor = cfg.model == 'arm_with_motor'
    data.qpos[0], data.qvel[0] = cfg.initial_state[:2]
    if motor:
        data.act[0] = cfg.initial_state[2]
    steps = round(T_END_S / cfg.control_period_s)
    out = np.empty((steps + 1, len(cfg.initial_state)))

    def state() -> list[float]:
        return [data.qpos[0], data.qvel[0], *([data.act[0]] if motor else [])]

    out[0] = state()
    for k in range(steps):
        u = torque(k * cfg.control_period_s)
        data.ctrl[0] = u / cfg.motor_resistance_ohm if motor else u
        mujoco.mj_step(model, data, nstep=cfg.physics_substeps)
        out[k + 1] = state()
    return out


def max_deviation(cfg: PlantConfig, model: Any) -> npt.NDArray[np.float64]:
    """Return the largest deviation of each state between the plant and MuJoCo over the run."""
    ours, theirs = project_run(cfg), mujoco_run(cfg, model)
    assert np.all(np.isfinite(ours)) and np.all(np.isfinite(theirs))
    dev: npt.NDArray[np.float64] = np.max(np.abs(ours - theirs), axis=0)
    return dev


def test_the_mujoco_model_has_the_arms_terms_and_no_others() -> None:
    cfg = paper()
    arm = cfg.build_model()
    assert isinstance(arm, SingleLinkArm)
    model = mujoco_model(cfg)
    assert (model.nq, model.nv, model.nu, model.na) == (1, 1, 1, 0)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.opt.timestep == 1e-4  # paper.yaml: 1 ms control period, 10 substeps
    assert model.dof_damping[0] == 0.0 and model.dof_armature[0] == 0.0
    assert model.dof_frictionloss[0] == 0.0 and model.jnt_stiffness[0] == 0.0
    assert not model.jnt_limited[0]
    assert model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    data = mujoco.MjData(model)
    for q in (0.0, 0.3, 1.0, -2.0, math.pi / 2, 3.0):
        data.qpos[0], data.qvel[0] = q, 0.0
        mujoco.mj_forward(model, data)
        # Inertia about the hinge and the gravity torque (MuJoCo's bias force at rest).
        assert data.qM[0] == pytest.approx(arm.inertia_kg_m2, rel=1e-15)
        gravity = 0.5 * arm.link_mass_kg * arm.gravity_m_s2 * arm.link_length_m * math.sin(q)
        assert data.qfrc_bias[0] == pytest.approx(gravity, rel=1e-14, abs=1e-14)
        assert data.qfrc_passive[0] == 0.0 and data.nefc == 0


def test_single_link_arm_follows_mujoco() -> None:
    cfg = paper()
    assert cfg.model == 'single_link_arm'
    dev = max_deviation(cfg, mujoco_model(cfg))
    assert np.all(dev <= TOLERANCE), f'max |plant - MuJoCo| (q, dq) = {dev.tolist()}'


def test_arm_with_motor_without_back_emf_follows_mujoco() -> None:
    cfg = paper(model='arm_with_motor', motor_back_emf_n_m_s=0.0, initial_state=[0.5, 0.0, 0.0])
    dev = max_deviation(cfg, mujoco_model(cfg))
    assert np.all(dev <= TOLERANCE), f'max |plant - MuJoCo| (q, dq, tau) = {dev.tolist()}'


def test_a_one_percent_inertia_error_shows() -> None:
    # The comparison is not vacuous: MuJoCo's arm with a 1 % larger inertia about the hinge.
    cfg = paper()
    dev = max_deviation(cfg, mujoco_model(cfg, inertia_scale=1.01))
    assert np.all(dev > 1e6 * TOLERANCE), f'max |plant - MuJoCo| (q, dq) = {dev.tolist()}'


def test_the_compiled_plant_with_viscous_friction_follows_mujocos_joint_damping() -> None:
    # The plant's joint effect F_v dq (hyst_sim.models.arm) against MuJoCo's joint damping,
    # both integrated by RK4 at the same step; the compiled plant itself is stepped here.
    viscous = 0.2
    cfg = paper(friction_viscous_n_m_s=viscous)
    arm = cfg.build_model()
    assert isinstance(arm, SingleLinkArm) and arm.effects.active
    p = plant_params(arm, LinearActuator(1.0), cfg.initial_state, cfg.physics_substeps)
    s = new_state(p)
    work = np.zeros(work_size(2))
    steps = round(T_END_S / cfg.control_period_s)
    ours = np.empty((steps + 1, 2))
    ours[0] = s.x
    for k in range(steps):
        t_s = k * cfg.control_period_s
        plant_step(p, s, torque(t_s), t_s, cfg.control_period_s, work, np.zeros(0), 0)
        ours[k + 1] = s.x
    h_s = cfg.control_period_s / cfg.physics_substeps
    model = mujoco.MjModel.from_xml_string(mjcf(arm, h_s, damping=viscous))
    assert model.dof_damping[0] == viscous
    dev = np.max(np.abs(ours - mujoco_run(cfg, model)), axis=0)
    assert np.all(dev <= TOLERANCE), f'max |plant - MuJoCo| (q, dq) = {dev.tolist()}'
    free = np.max(np.abs(ours - project_run(paper())), axis=0)
    assert np.all(free > 1e-3)  # the damping acts: without it the arm moves otherwise
