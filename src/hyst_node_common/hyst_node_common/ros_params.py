"""
ROS 2 adapter for :mod:`hyst_node_common.paramspec`: descriptors, declaration, reading.

Used by the plant and controller nodes: every parameter is declared with a descriptor (type,
description, range, read-only flag) and the default taken from the packaged ``paper.yaml``.
"""

# mypy: allow-untyped-calls, implicit-reexport, disable-error-code="import-untyped"
# (rclpy 7.1 and the ROS message packages ship no complete type information)
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from hyst_node_common.param_file import default_param_file, load_param_file, node_section
from hyst_node_common.paramspec import ConfigError, ParamSpec

_TYPES = {
    'double': ParameterType.PARAMETER_DOUBLE,
    'int': ParameterType.PARAMETER_INTEGER,
    'bool': ParameterType.PARAMETER_BOOL,
    'string': ParameterType.PARAMETER_STRING,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Return the ROS parameter descriptor of ``spec``."""
    desc = ParameterDescriptor(
        name=spec.name,
        type=_TYPES[spec.kind],
        description=spec.description,
        read_only=spec.read_only,
        additional_constraints=spec.allowed(),
    )
    if spec.kind == 'double' and spec.minimum is not None and spec.maximum is not None:
        desc.floating_point_range = [
            FloatingPointRange(
                from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0
            )
        ]
    if spec.kind == 'int' and spec.minimum is not None and spec.maximum is not None:
        desc.integer_range = [
            IntegerRange(from_value=int(spec.minimum), to_value=int(spec.maximum), step=1)
        ]
    return desc


def packaged_defaults(section: str) -> dict[str, Any]:
    """Return the default values of ``section`` (with its ``/**`` ones) from ``paper.yaml``."""
    return node_section(load_param_file(default_param_file()), section)


def declare_and_read(
    node: Node, specs: Sequence[ParamSpec], section: str, defaults: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """
    Declare every parameter of ``specs`` on ``node`` and return their values.

    Overrides (``--params-file``, ``-p``, ``parameter_overrides=``) that name no declared
    parameter are errors, as are values of the wrong type or out of range.
    :raises ConfigError: naming the parameter, the value and what is allowed.
    """
    values = dict(packaged_defaults(section) if defaults is None else defaults)
    known = {s.name for s in specs}
    overrides = getattr(node, '_parameter_overrides', {})
    unknown = sorted(
        k
        for k in overrides
        if k not in known and k != 'use_sim_time' and not k.startswith('qos_overrides.')
    )
    if unknown:
        raise ConfigError(
            f'unknown parameter {section}.{unknown[0]} = '
            f'{overrides[unknown[0]].value!r} (known: {", ".join(sorted(known))})'
        )
    for spec in specs:
        if spec.name in overrides and spec.kind in ('double', 'double_array'):
            # An integer where a double is expected (``-p x:=1``, ``x: [10, 10]``) is accepted,
            # as the project's tools accept it.
            overrides[spec.name] = as_declared_type(overrides[spec.name], spec.kind)
        if spec.name not in values:
            raise ConfigError(
                f'no default for parameter {section}.{spec.name} in {default_param_file()}'
            )
        default = values[spec.name]
        if spec.kind == 'double_array':
            default = [float(x) for x in default]
        elif spec.kind == 'double' and isinstance(default, int):
            default = float(default)
        try:
            node.declare_parameter(spec.name, default, descriptor(spec))
        except (
            InvalidParameterTypeException,
            InvalidParameterValueException,
            ParameterException,
        ) as exc:
            given = overrides[spec.name].value if spec.name in overrides else default
            raise ConfigError(
                f'parameter {section}.{spec.name} = {given!r} is invalid: {exc}; '
                f'allowed: {spec.allowed()}'
            ) from None
    return {s.name: plain_value(node.get_parameter(s.name).value) for s in specs}


def double_kinds(specs: Sequence[ParamSpec]) -> dict[str, str]:
    """Return ``{name: kind}`` of the ``double`` and ``double_array`` parameters of ``specs``."""
    return {s.name: s.kind for s in specs if s.kind in ('double', 'double_array')}


def as_declared_type(param: Parameter, kind: str | None) -> Parameter:
    """
    Return ``param`` with an integer (array) value as double (array) if ``kind`` wants one.

    Other values are returned unchanged (the descriptor check then refuses a wrong type).
    """
    if kind == 'double' and param.type_ == Parameter.Type.INTEGER:
        return Parameter(param.name, Parameter.Type.DOUBLE, float(param.value))
    if kind == 'double_array' and param.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(param.name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in param.value])
    return param


def plain_value(value: Any) -> Any:
    """Return ROS parameter values as plain Python (arrays as lists)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return list(value)
    return value
