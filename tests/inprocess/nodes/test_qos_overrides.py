"""qos_overrides.* work on the state and command endpoints, and a stray one is refused."""

from __future__ import annotations

import pytest
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy

from adaptive_ctrl.controller_node import ControllerNode
from hyst_node_common.paramspec import ConfigError
from hyst_sim.plant_node import PlantNode


def test_overrides_change_the_endpoints_qos(ros_context: Context) -> None:
    plant = PlantNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('qos_overrides./joint_states.publisher.depth', value=5),
            Parameter(
                'qos_overrides./effort_controller/commands.subscription.reliability',
                value='best_effort',
            ),
        ],
    )
    ctrl = ControllerNode(
        context=ros_context,
        parameter_overrides=[Parameter('qos_overrides./joint_states.subscription.depth', value=3)],
    )
    try:
        assert plant.state_pub.qos_profile.depth == 5
        assert plant.command_sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert ctrl.state_sub.qos_profile.depth == 3
        # Without an override, the parameter files' values.
        assert ctrl.command_pub.qos_profile.depth == ctrl.config.qos_depth
        assert ctrl.has_parameter('qos_overrides./effort_controller/commands.publisher.depth')
    finally:
        plant.destroy_node()
        ctrl.destroy_node()


@pytest.mark.parametrize('node', [PlantNode, ControllerNode])
def test_an_override_of_no_endpoint_is_refused(ros_context: Context, node: type) -> None:
    with pytest.raises(
        ConfigError, match=r'qos_overrides\./jointstates\.publisher\.depth names no'
    ):
        node(
            context=ros_context,
            parameter_overrides=[Parameter('qos_overrides./jointstates.publisher.depth', value=5)],
        )
