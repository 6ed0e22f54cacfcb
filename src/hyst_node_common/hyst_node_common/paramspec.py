"""
Declarative parameter schemas and their validation, shared by the nodes and the tools.

A :class:`ParamSpec` describes one ROS 2 parameter (type, unit, range, choices, whether it may
change at run time). :func:`validate_params` checks a mapping of values against a schema and
raises :class:`ConfigError` with a message that names the parameter, the value and what is
allowed. :class:`NodeConfig` is the base of a node's frozen config dataclass (built from its
schema, back to a parameter mapping). Default values are not kept here: they live in
``config/paper.yaml`` only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
import math
from typing import Any, ClassVar, Literal, Self

ParamKind = Literal['double', 'int', 'bool', 'string', 'double_array', 'string_array']
ParamValue = float | int | bool | str | tuple[float, ...] | tuple[str, ...]


class ConfigError(ValueError):
    """A parameter value or parameter file is invalid; the message says which and why."""


@dataclass(frozen=True)
class ParamSpec:
    """
    Schema of one parameter.

    :param name: parameter name as in the YAML file.
    :param kind: value type.
    :param description: one line for the parameter descriptor (unit included).
    :param minimum: inclusive lower bound for numbers and array elements (None: unbounded).
    :param maximum: inclusive upper bound for numbers and array elements (None: unbounded).
    :param exclusive_minimum: if True the lower bound itself is not allowed.
    :param choices: allowed strings for a ``string`` parameter.
    :param min_length: smallest array length.
    :param read_only: False if the parameter may be changed while the node runs.
    """

    name: str
    kind: ParamKind
    description: str
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    choices: tuple[str, ...] | None = None
    min_length: int = 0
    read_only: bool = True

    def allowed(self) -> str:
        """Return a human-readable statement of the allowed values."""
        if self.choices is not None:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        parts: list[str] = []
        if self.kind in ('double', 'int', 'double_array'):
            lo = '-inf' if self.minimum is None else repr(self.minimum)
            hi = 'inf' if self.maximum is None else repr(self.maximum)
            left = '(' if self.exclusive_minimum or self.minimum is None else '['
            right = ']' if self.maximum is not None else ')'
            parts.append(f'finite, in {left}{lo}, {hi}{right}')
        if self.kind.endswith('_array') and self.min_length:
            parts.append(f'at least {self.min_length} elements')
        return '; '.join(parts) if parts else self.kind

    def check(self, value: object, section: str) -> ParamValue:
        """Return the value converted to its canonical type, or raise :class:`ConfigError`."""
        where = f'{section}.{self.name}' if section else self.name
        try:
            return self._convert(value)
        except _Reject as exc:
            raise ConfigError(
                f'parameter {where} = {value!r} is invalid: {exc}; allowed: {self.allowed()}'
            ) from None

    def _convert(self, value: object) -> ParamValue:
        if self.kind == 'bool':
            if not isinstance(value, bool):
                raise _Reject('expected a bool')
            return value
        if self.kind == 'string':
            if not isinstance(value, str):
                raise _Reject('expected a string')
            if self.choices is not None and value not in self.choices:
                raise _Reject('not an allowed choice')
            return value
        if self.kind == 'int':
            if isinstance(value, bool) or not isinstance(value, int):
                raise _Reject('expected an integer')
            self._check_number(float(value))
            return value
        if self.kind == 'double':
            return self._check_number(_as_float(value))
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            raise _Reject('expected an array')
        if len(value) < self.min_length:
            raise _Reject(f'has {len(value)} elements')
        if self.kind == 'string_array':
            if not all(isinstance(v, str) for v in value):
                raise _Reject('expected an array of strings')
            return tuple(str(v) for v in value)
        return tuple(self._check_number(_as_float(v)) for v in value)

    def _check_number(self, x: float) -> float:
        if not math.isfinite(x):
            raise _Reject('not finite')
        if self.minimum is not None:
            if x < self.minimum or (self.exclusive_minimum and x == self.minimum):
                raise _Reject('below the minimum')
        if self.maximum is not None and x > self.maximum:
            raise _Reject('above the maximum')
        return x


class _Reject(Exception):
    """Internal: reason a value was rejected."""


def _as_float(value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _Reject('expected a number')
    return float(value)


def validate_params(
    specs: Sequence[ParamSpec], values: Mapping[str, object], section: str
) -> dict[str, ParamValue]:
    """
    Check every value against its spec; unknown or missing names are errors.

    :param specs: the schema.
    :param values: name -> raw value (from YAML or from ROS parameters).
    :param section: name used in messages, e.g. ``'/plant'``.
    :returns: name -> canonical value (numbers as float/int, arrays as tuples).
    :raises ConfigError: naming the first offending parameter.
    """
    by_name = {s.name: s for s in specs}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise ConfigError(
            f'unknown parameter {section}.{unknown[0]} (known: {", ".join(sorted(by_name))})'
        )
    missing = [s.name for s in specs if s.name not in values]
    if missing:
        raise ConfigError(f'missing parameter {section}.{missing[0]}')
    return {s.name: s.check(values[s.name], section) for s in specs}


def config_to_params(config: object) -> dict[str, Any]:
    """Return a frozen config dataclass as a plain parameter mapping (arrays as lists)."""
    if not is_dataclass(config) or isinstance(config, type):
        raise TypeError(f'expected a config dataclass instance, got {type(config).__name__}')
    out: dict[str, Any] = {}
    for f in fields(config):
        value = getattr(config, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


class NodeConfig:
    """
    Base of a node's frozen config dataclass: built from its schema, back to parameters.

    A subclass (a ``@dataclass(frozen=True)`` with one field per parameter) sets ``PARAMS``, its
    schema, and ``SECTION``, its parameter-file section, and overrides
    :meth:`check_consistency` for the relations between parameters.
    """

    PARAMS: ClassVar[tuple[ParamSpec, ...]]
    SECTION: ClassVar[str]

    @classmethod
    def from_params(cls, values: Mapping[str, object], section: str | None = None) -> Self:
        """Validate a full parameter mapping and return the config, or raise ConfigError."""
        where = cls.SECTION if section is None else section
        checked = validate_params(cls.PARAMS, values, where)
        cfg = cls(**checked)
        cfg.check_consistency(where)
        return cfg

    def to_params(self) -> dict[str, Any]:
        """Return the parameters as a plain mapping (arrays as lists), for YAML and ROS."""
        return config_to_params(self)

    def replace(self, changes: Mapping[str, object], section: str | None = None) -> Self:
        """Return a validated copy with ``changes`` applied (all checks re-run)."""
        params = self.to_params()
        params.update(changes)
        return self.from_params(params, section)

    def check_consistency(self, section: str) -> None:
        """Check the relations between parameters; raise ConfigError naming them."""
