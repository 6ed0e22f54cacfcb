"""
The QoS of state and commands (reliable, volatile, keep-last) and the overrides a user may set.

The state, command, controller-state and clock endpoints are created with
:func:`overridable` (rclpy's QoSOverridingOptions, default policies: history, depth,
reliability), so that ``qos_overrides./joint_states.subscription.depth`` and the like work as
in other ROS 2 nodes; :func:`check_qos_overrides` refuses at start an override that names no
endpoint of the node, instead of ignoring it.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions

from hyst_node_common.paramspec import ConfigError

QOS_OVERRIDES_PREFIX = 'qos_overrides.'


def reliable_qos(depth: int) -> QoSProfile:
    """Return the reliable, volatile, keep-last QoS of ``depth`` used for state and commands."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
    )


def overridable() -> QoSOverridingOptions:
    """Return the QoS overriding options of the endpoints: history, depth, reliability."""
    return QoSOverridingOptions.with_default_policies()


def check_qos_overrides(node: Node) -> None:
    """
    Refuse a ``qos_overrides.*`` override that no endpoint of ``node`` declared.

    :raises ConfigError: naming the override and the ones the node declares.
    """
    overrides = getattr(node, '_parameter_overrides', {})
    declared = sorted(n for n in node._parameters if n.startswith(QOS_OVERRIDES_PREFIX))
    for name in sorted(overrides):
        if name.startswith(QOS_OVERRIDES_PREFIX) and name not in declared:
            raise ConfigError(
                f'parameter {name} names no QoS policy of an endpoint of '
                f'{node.get_fully_qualified_name()} (declared: {", ".join(declared) or "none"})'
            )
