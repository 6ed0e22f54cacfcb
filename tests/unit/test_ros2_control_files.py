"""
The ros2_control example files agree with the project's parameters and topic names.

``config/ros2_control/controllers.yaml`` (the controller manager, a joint state broadcaster and
an effort controller) and ``config/ros2_control/single_link_arm.urdf`` (the one-link arm with
its ros2_control system) are read as text (YAML, XML) and checked against ``config/paper.yaml``
and ``hyst_node_common.topics``: the joint, the interfaces and their limits, the initial state,
the inertia and the gravity axis, and the topics the controllers give. No ROS is needed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any
import xml.etree.ElementTree as ET

import pytest
import yaml

from hyst_node_common import topics

REPO_ROOT = Path(__file__).resolve().parents[2]
FILES = REPO_ROOT / 'config' / 'ros2_control'
BROADCASTER_TYPE = 'joint_state_broadcaster/JointStateBroadcaster'
EFFORT_TYPE = 'effort_controllers/JointGroupEffortController'


def _sections(path: Path) -> dict[str, dict[str, Any]]:
    """
    Return node name -> ``ros__parameters`` of a ROS 2 parameter file.

    The keys ``/name``, ``/**/name`` and ``name`` all name the node ``name``.
    """
    data = yaml.safe_load(path.read_text(encoding='utf-8'))
    found: dict[str, dict[str, Any]] = {}
    for key, section in data.items():
        name = key.rsplit('/', 1)[-1]
        assert name not in found, f'{path.name}: two sections for {name}'
        found[name] = section['ros__parameters']
    return found


@pytest.fixture(scope='module')
def paper() -> dict[str, dict[str, Any]]:
    return _sections(REPO_ROOT / 'config' / 'paper.yaml')


@pytest.fixture(scope='module')
def controllers() -> dict[str, dict[str, Any]]:
    return _sections(FILES / 'controllers.yaml')


@pytest.fixture(scope='module')
def urdf() -> ET.Element:
    return ET.parse(FILES / 'single_link_arm.urdf').getroot()


def _only(root: ET.Element, path: str) -> ET.Element:
    """Return the one element at ``path`` (fail if there are none or several)."""
    found = root.findall(path)
    assert len(found) == 1, f'{len(found)} elements at {path}'
    return found[0]


def _floats(text: str | None) -> list[float]:
    """Return the numbers of an attribute such as ``xyz="0 0 -0.5"``."""
    return [float(x) for x in (text or '').split()]


def _params(element: ET.Element) -> dict[str, str]:
    """Return the ``<param name=...>`` children of a ros2_control element."""
    return {p.get('name', ''): (p.text or '').strip() for p in element.findall('param')}


def test_joint_name_is_the_papers(
    paper: dict[str, dict[str, Any]],
    controllers: dict[str, dict[str, Any]],
    urdf: ET.Element,
) -> None:
    name = paper['plant']['joint_name']
    assert name == paper['controller']['joint_name'] == 'joint1'
    joint = _only(urdf, "joint[@name='joint1']")
    assert joint.get('type') == 'revolute'
    control_joints = [j.get('name') for j in _only(urdf, 'ros2_control').findall('joint')]
    assert control_joints == [name]
    # the effort controller commands exactly the joints of the ros2_control system
    assert controllers['effort_controller']['joints'] == control_joints


def test_controller_manager(
    paper: dict[str, dict[str, Any]], controllers: dict[str, dict[str, Any]]
) -> None:
    manager = controllers['controller_manager']
    assert manager['update_rate'] == 1000
    for node in ('plant', 'controller'):
        assert manager['update_rate'] * paper[node]['control_period_s'] == pytest.approx(1.0)
    assert manager['joint_state_broadcaster'] == {'type': BROADCASTER_TYPE}
    assert manager['effort_controller'] == {'type': EFFORT_TYPE}
    assert set(controllers) == {
        'controller_manager',
        'joint_state_broadcaster',
        'effort_controller',
    }


def _named(controllers: dict[str, dict[str, Any]], kind: str) -> str:
    """Return the name of the one controller of type ``kind`` of the controller manager."""
    manager = controllers['controller_manager']
    names = [n for n, v in manager.items() if isinstance(v, dict) and v.get('type') == kind]
    assert len(names) == 1, f'{len(names)} controllers of type {kind}'
    return names[0]


def test_topics_are_the_nodes(controllers: dict[str, dict[str, Any]]) -> None:
    # JointGroupEffortController subscribes to ~/commands (std_msgs/Float64MultiArray): the
    # controller's name + /commands. The broadcaster publishes joint_states
    # (sensor_msgs/JointState), in its own namespace only with use_local_topics. Compared
    # without the leading '/' (the nodes create them as relative names).
    effort = _named(controllers, EFFORT_TYPE)
    assert f'{effort}/commands' == topics.COMMAND_TOPIC.lstrip('/')
    broadcaster = _named(controllers, BROADCASTER_TYPE)
    local = controllers[broadcaster].get('use_local_topics', False)
    state = f'{broadcaster}/joint_states' if local else 'joint_states'
    assert state == topics.STATE_TOPIC.lstrip('/')


def test_interfaces_and_limits(paper: dict[str, dict[str, Any]], urdf: ET.Element) -> None:
    system = _only(urdf, 'ros2_control')
    assert system.get('type') == 'system' and system.get('name')
    assert _only(system, 'hardware/plugin').text == 'mock_components/GenericSystem'
    joint = _only(system, 'joint')
    commands = joint.findall('command_interface')
    assert [c.get('name') for c in commands] == ['effort']
    # the effort command is v: |v| <= command_limit at the plant and at the controller
    limit = paper['plant']['command_limit']
    assert paper['controller']['command_limit'] == limit
    bounds = _params(commands[0])
    assert (float(bounds['min']), float(bounds['max'])) == (-limit, limit)
    states = {s.get('name'): _params(s) for s in joint.findall('state_interface')}
    assert list(states) == ['position', 'velocity']
    position0, velocity0 = paper['plant']['initial_state']
    assert float(states['position']['initial_value']) == position0 == 0.5
    assert float(states['velocity'].get('initial_value', '0')) == velocity0
    # the URDF's joint limits: |u| (torque_limit_n_m) and the controller's plausibility bounds
    joint_limit = _only(urdf, "joint[@name='joint1']/limit")
    assert float(joint_limit.get('effort', 'nan')) == paper['plant']['torque_limit_n_m']
    controller = paper['controller']
    assert float(joint_limit.get('velocity', 'nan')) == controller['state_velocity_limit_rad_s']
    position_limit = controller['state_position_limit_rad']
    assert float(joint_limit.get('lower', 'nan')) == -position_limit
    assert float(joint_limit.get('upper', 'nan')) == position_limit


def test_link_is_the_papers_arm(paper: dict[str, dict[str, Any]], urdf: ET.Element) -> None:
    plant = paper['plant']
    assert plant['model'] == 'single_link_arm'
    mass, length = plant['link_mass_kg'], plant['link_length_m']
    joint = _only(urdf, "joint[@name='joint1']")
    link_name = _only(joint, 'child').get('link')
    link = _only(urdf, f"link[@name='{link_name}']")
    assert float(_only(link, 'inertial/mass').get('value', 'nan')) == mass
    com = _floats(_only(link, 'inertial/origin').get('xyz'))
    axis = _floats(_only(joint, 'axis').get('xyz'))
    assert _floats(_only(joint, 'origin').get('rpy')) == [0.0, 0.0, 0.0]
    # the gravity term 1/2 m_1 g l sin q: the centre of mass at l/2 from the joint, straight
    # down (-z, against gravity +z up) at q = 0, and the axis horizontal, across the link
    assert com == [0.0, 0.0, -length / 2]
    assert axis == [0.0, 1.0, 0.0]
    # the inertia about the joint axis (parallel axes) is the paper's M
    inertia = {k: float(v) for k, v in _only(link, 'inertial/inertia').attrib.items()}
    distance_sq = sum(c * c for c, a in zip(com, axis) if a == 0.0)
    about_joint = inertia['iyy'] + mass * distance_sq
    assert about_joint == pytest.approx(plant['inertia_kg_m2'], abs=1e-12)
    assert inertia['ixy'] == inertia['ixz'] == inertia['iyz'] == 0.0
    ixx, iyy, izz = inertia['ixx'], inertia['iyy'], inertia['izz']
    assert min(ixx, iyy, izz) > 0 and ixx + iyy >= izz and iyy + izz >= ixx and izz + ixx >= iyy
    # the link is l long: its cylinder, and its tip l from the joint
    cylinder = _only(link, 'visual/geometry/cylinder')
    assert float(cylinder.get('length', 'nan')) == length
    tips = [j for j in urdf.findall('joint') if _only(j, 'parent').get('link') == link_name]
    assert [_floats(_only(j, 'origin').get('xyz')) for j in tips] == [[0.0, 0.0, -length]]


def test_gravity_torque_of_the_urdf_is_the_papers(
    paper: dict[str, dict[str, Any]], urdf: ET.Element
) -> None:
    # The torque of gravity (0, 0, -m g) at the centre of mass, turned by q about the axis,
    # is -1/2 m_1 g l sin q about the axis: the paper's term, at a few angles.
    plant = paper['plant']
    mass, g, length = plant['link_mass_kg'], plant['gravity_m_s2'], plant['link_length_m']
    cx, cy, cz = _floats(_only(urdf, "link[@name='link1']/inertial/origin").get('xyz'))
    assert _floats(_only(urdf, "joint[@name='joint1']/axis").get('xyz')) == [0.0, 1.0, 0.0]
    for q in (-2.0, -0.5, 0.0, 0.5, 1.0, 3.0):
        # rotation about y by q: x' = x cos q + z sin q, z' = -x sin q + z cos q
        x, z = cx * math.cos(q) + cz * math.sin(q), -cx * math.sin(q) + cz * math.cos(q)
        torque_y = z * 0.0 - x * (-mass * g)  # (r x F)_y = z F_x - x F_z
        assert cy == 0.0
        assert torque_y == pytest.approx(-0.5 * mass * g * length * math.sin(q), abs=1e-12)
