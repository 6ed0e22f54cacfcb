"""
Declarative parameter schemas and their validation, shared by the nodes and the tools.

A :class:`ParamSpec` describes one ROS 2 parameter (type, unit, range, choices, whether it may
change at run time). :func:`validate_params` checks a mapping of values against a schema and
raises :class:`ConfigError` with a message that names the parameter, the value and what is
allowed. :class:`NodeConfig` is the base of a node's frozen config dataclass (built from its
schema, back to a parameter mapping); with :func:`node_config` each field declares its parameter
(:func:`param`, :func:`param_of`; a range as an interval, ``'(0, 1]'``), or holds a group of
parameters declared elsewhere (:func:`param_group`), and the schema is derived from the fields.
Default values are not kept here: they live in ``config/paper.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, Field, field, fields, replace
import math
import re
from types import MappingProxyType
from typing import (
    Any,
    ClassVar,
    dataclass_transform,
    Final,
    get_type_hints,
    Literal,
    Self,
    TypeVar,
)

ParamKind = Literal['double', 'int', 'bool', 'string', 'double_array', 'string_array']
ParamValue = float | int | bool | str | tuple[float, ...] | tuple[str, ...]
# The type of a config field that holds a parameter of each kind.
FIELD_TYPES: Final[dict[ParamKind, object]] = {
    'double': float,
    'int': int,
    'bool': bool,
    'string': str,
    'double_array': tuple[float, ...],
    'string_array': tuple[str, ...],
}
_SPEC_KEY: Final = 'hyst_node_common.param'  # a parameter field's metadata key of its spec
_GROUP_KEY: Final = 'hyst_node_common.param_group'  # the metadata key of a group field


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


class NodeConfig:
    """
    Base of a node's frozen config dataclass: built from its schema, back to parameters.

    A subclass (a frozen dataclass with one field per parameter, made by :func:`node_config`
    or one that sets ``PARAMS``, its schema, itself) sets ``SECTION``, its parameter-file
    section, and overrides :meth:`check_consistency` for the relations between parameters.
    ``GROUP_PARAMS`` are the parameters its :func:`param_group` field (``GROUP_FIELD``, set by
    :func:`node_config`) holds, ``DEFAULTS`` the default values of parameters the packaged
    parameter file does not list.
    """

    PARAMS: ClassVar[tuple[ParamSpec, ...]]
    SECTION: ClassVar[str]
    GROUP_PARAMS: ClassVar[tuple[ParamSpec, ...]] = ()
    GROUP_FIELD: ClassVar[str] = ''
    DEFAULTS: ClassVar[Mapping[str, ParamValue]] = {}
    __dataclass_fields__: ClassVar[dict[str, Field[Any]]]  # set by the dataclass decorator

    @classmethod
    def from_params(cls, values: Mapping[str, object], section: str | None = None) -> Self:
        """Validate a full parameter mapping and return the config, or raise ConfigError."""
        where = cls.SECTION if section is None else section
        checked = validate_params(cls.PARAMS, values, where)
        group = {s.name for s in cls.GROUP_PARAMS}
        fields_: dict[str, object] = {k: v for k, v in checked.items() if k not in group}
        if cls.GROUP_FIELD:
            fields_[cls.GROUP_FIELD] = MappingProxyType({k: checked[k] for k in group})
        cfg = cls(**fields_)
        cfg.check_consistency(where)
        return cfg

    def value(self, name: str) -> ParamValue:
        """Return the value of the parameter ``name`` (a field's or a group's)."""
        if name in self.__dataclass_fields__:
            value: ParamValue = getattr(self, name)
            return value
        group: Mapping[str, ParamValue] = (
            getattr(self, self.GROUP_FIELD) if self.GROUP_FIELD else {}
        )
        if name in group:
            return group[name]
        raise KeyError(f'{type(self).__name__} has no parameter {name!r}')

    def number(self, name: str) -> float:
        """Return the value of the ``double`` parameter ``name``."""
        value = self.value(name)
        if isinstance(value, bool) or not isinstance(value, float):
            raise TypeError(f'parameter {name} = {value!r} is not a double')
        return value

    def to_params(self) -> dict[str, Any]:
        """Return the parameters as a plain mapping (arrays as lists), for YAML and ROS."""
        values = {s.name: self.value(s.name) for s in self.PARAMS}
        return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}

    def replace(self, changes: Mapping[str, object], section: str | None = None) -> Self:
        """Return a validated copy with ``changes`` applied (all checks re-run)."""
        params = self.to_params()
        params.update(changes)
        return self.from_params(params, section)

    def check_consistency(self, section: str) -> None:
        """Check the relations between parameters; raise ConfigError naming them."""

    def relation_error(self, section: str, first: str, second: str, need: str) -> ConfigError:
        """Return the error of parameters ``first`` and ``second`` that break ``need``."""
        return ConfigError(
            f'parameters {section}.{first} = {self.value(first)!r} and '
            f'{section}.{second} = {self.value(second)!r}: need {need}'
        )


def param_spec(
    name: str,
    kind: ParamKind,
    description: str,
    interval: str | None = None,
    *,
    live: bool = False,
    choices: tuple[str, ...] | None = None,
    min_length: int = 0,
    minimum: float | None = None,
    maximum: float | None = None,
    exclusive_minimum: bool = False,
) -> ParamSpec:
    """
    Return a :class:`ParamSpec`, its range stated as ``interval`` or by the keyword bounds.

    The range of a number (or of array elements) is either ``interval`` (:func:`parse_interval`,
    e.g. ``'(0, 1]'``) or ``minimum``, ``maximum`` and ``exclusive_minimum``; ``live``: the
    parameter may change while the node runs.

    :raises ValueError: if ``interval`` is malformed or given with the keyword bounds.
    """
    if interval is not None:
        if minimum is not None or maximum is not None or exclusive_minimum:
            raise ValueError(f'interval {interval!r} given with minimum, maximum too')
        minimum, maximum, exclusive_minimum = parse_interval(interval, kind)
    return ParamSpec(
        name, kind, description, minimum, maximum, exclusive_minimum, choices, min_length, not live
    )


def param(
    kind: ParamKind,
    description: str,
    interval: str | None = None,
    *,
    live: bool = False,
    choices: tuple[str, ...] | None = None,
    min_length: int = 0,
    minimum: float | None = None,
    maximum: float | None = None,
    exclusive_minimum: bool = False,
) -> Any:
    """
    Return a config field (no default) that declares its parameter (:func:`param_spec`).

    The parameter's name is the field's, given by :func:`node_config`.
    """
    spec = param_spec(
        '',
        kind,
        description,
        interval,
        live=live,
        choices=choices,
        min_length=min_length,
        minimum=minimum,
        maximum=maximum,
        exclusive_minimum=exclusive_minimum,
    )
    return param_of(spec)


_NUMBER_KINDS: Final = ('double', 'int', 'double_array')
_INTERVAL: Final = re.compile(r'([\[(])\s*([^,\s]+)\s*,\s*([^,\s]+)\s*([\])])')


def parse_interval(text: str, kind: ParamKind) -> tuple[float | None, float | None, bool]:
    """
    Return ``(minimum, maximum, exclusive_minimum)`` of an interval such as ``'(0, 1]'``.

    ``[``/``(`` open it including/excluding the lower bound; it closes with ``]`` (an exclusive
    maximum is not supported). ``(-inf`` and ``inf)`` leave a side unbounded (None). The bounds
    of an ``int`` parameter are whole numbers, converted to int (exactly, if written as digits).

    :raises ValueError: naming the interval, if it is malformed, empty or given to a parameter
        that is not a number or an array of numbers.
    """
    match = _INTERVAL.fullmatch(text)
    if kind not in _NUMBER_KINDS or match is None:
        raise ValueError(
            f'malformed interval {text!r} of a {kind} parameter: expected one like '
            "'[0, 1e6]', '(0, 1]' or '[1, inf)' for a number or an array of numbers"
        )
    left, lo_text, hi_text, right = match.groups()
    try:
        lo, hi = _bound(lo_text, kind), _bound(hi_text, kind)
    except ValueError as exc:
        raise ValueError(f'malformed interval {text!r}: {exc}') from None
    if not lo < hi:
        raise ValueError(f'malformed interval {text!r}: need lower bound < upper bound')
    if lo == -math.inf and left == '[':
        raise ValueError(f'malformed interval {text!r}: write (-inf for no lower bound')
    if (hi == math.inf) != (right == ')'):
        raise ValueError(
            f'malformed interval {text!r}: close with ] (an exclusive maximum is not '
            'supported), or with inf) for no upper bound'
        )
    minimum = None if lo == -math.inf else lo
    return minimum, None if hi == math.inf else hi, left == '(' and minimum is not None


def _bound(text: str, kind: ParamKind) -> float:
    """Return a bound of an interval: for an ``int`` parameter an int (exact), else a float."""
    try:
        value = float(text)
    except ValueError:
        raise ValueError('its bounds are not numbers') from None
    if kind != 'int' or math.isinf(value):
        return value
    if not value.is_integer():
        raise ValueError('bounds of an int are whole numbers')
    return int(text) if text.lstrip('+-').isdigit() else int(value)


def param_of(spec: ParamSpec) -> Any:
    """
    Return a config field (no default) declared by ``spec``, shared or built by a helper.

    A spec of empty name takes the field's name (given by :func:`node_config`); any other must be
    named as the field.
    """
    return field(metadata={_SPEC_KEY: spec})


def param_group() -> Any:
    """
    Return a config field that holds the values of its class's ``GROUP_PARAMS``.

    A read-only mapping, name -> value; :meth:`NodeConfig.value` reads one. In the schema
    the group's parameters stand where the field is declared.
    """
    return field(metadata={_GROUP_KEY: True}, hash=False)


def _field_spec(owner: type, f: Field[Any], annotation: object) -> ParamSpec:
    """
    Return the spec that the field ``f`` of ``owner`` declares, named after the field.

    :raises TypeError: if the field has no spec, a spec of another name, or a type that is not
        the one of its kind (:data:`FIELD_TYPES`).
    """
    where = f'{owner.__name__}.{f.name}'
    spec = f.metadata.get(_SPEC_KEY)
    if not isinstance(spec, ParamSpec):
        raise TypeError(f'{where} declares no parameter: give it param(...) or param_of(...)')
    if not spec.name:
        spec = replace(spec, name=f.name)
    elif spec.name != f.name:
        raise TypeError(f'{where} is given the spec of parameter {spec.name}')
    expected = FIELD_TYPES[spec.kind]
    if annotation != expected:
        raise TypeError(
            f'{where} is of type {_type_text(annotation)}; a {spec.kind} parameter is of '
            f'type {_type_text(expected)}'
        )
    return spec


def _type_text(annotation: object) -> str:
    return annotation.__name__ if isinstance(annotation, type) else str(annotation)


ConfigT = TypeVar('ConfigT', bound=NodeConfig)


@dataclass_transform(frozen_default=True, field_specifiers=(param, param_of, param_group))
def node_config(cls: type[ConfigT]) -> type[ConfigT]:
    """
    Make a :class:`NodeConfig` subclass a frozen dataclass whose fields declare its parameters.

    Every field is a :func:`param` or a :func:`param_of`, or the one :func:`param_group`;
    ``PARAMS``, the schema, is their specs in the fields' order, the group's in its place.

    :raises TypeError: naming the class, if it sets ``PARAMS``, has ``GROUP_PARAMS`` but not
        one group field (or the reverse), or two of its parameters share a name.
    """
    if 'PARAMS' in vars(cls):
        raise TypeError(f'{cls.__name__} sets PARAMS: node_config derives it from the fields')
    config = dataclass(frozen=True)(cls)
    annotations = get_type_hints(config)
    groups = [f for f in fields(config) if f.metadata.get(_GROUP_KEY)]
    if len(groups) != (1 if config.GROUP_PARAMS else 0):
        raise TypeError(f'{cls.__name__}: one param_group() field holds GROUP_PARAMS, if any')
    specs: list[ParamSpec] = []
    for f in fields(config):
        if f.metadata.get(_GROUP_KEY):
            specs += config.GROUP_PARAMS
        else:
            specs.append(_field_spec(config, f, annotations[f.name]))
    names = [s.name for s in specs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise TypeError(f'{cls.__name__}: parameter {twice[0]} is declared twice')
    config.PARAMS = tuple(specs)
    config.GROUP_FIELD = groups[0].name if groups else ''
    return config
