"""
Parameter references of the studies: which ``/plant`` or ``/controller`` value a name means.

A name maps to its section through the schemas (:data:`hyst_sim.config.PLANT_PARAMS`,
:data:`adaptive_ctrl.config.CONTROLLER_PARAMS`); ``/plant.NAME`` or ``/controller.NAME`` picks
a section explicitly, and ``NAME_i`` is element i (1-based) of an array (``gains_k_2`` is k_2).
``hysteresis_gamma`` is in both sections: unqualified it is the plant's (the real hysteresis;
the controller keeps its known value unless ``/controller.hysteresis_gamma`` is given as well).

Also the small parsing rules that the grid, sample and bound specs share: splitting at a
separator outside brackets, YAML values, numbers, and error messages prefixed with where the
bad value stood.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
import dataclasses
from dataclasses import dataclass
import re
from typing import Any

from adaptive_ctrl.config import CONTROLLER_PARAMS
from hyst_lab.offline.params import RunConfig
from hyst_node_common.paramspec import ConfigError, ParamSpec, ParamValue
from hyst_sim.config import PLANT_PARAMS

SECTIONS: dict[str, tuple[ParamSpec, ...]] = {
    '/plant': PLANT_PARAMS,
    '/controller': CONTROLLER_PARAMS,
}
# Names in both schemas that mean the same physical quantity: unqualified, the plant's.
PREFERRED_SECTION = {'hysteresis_gamma': '/plant'}
SWEEPABLE_KINDS = ('double', 'int', 'double_array', 'bool', 'string')


@dataclass(frozen=True)
class ParamRef:
    """
    One parameter of the ``/plant`` or ``/controller`` section, or one element of an array.

    ``element`` (0-based) selects one element of a double array, written ``NAME_i``
    (1-based, as the paper's k_1, k_2): ``gains_k_2`` is k_2.
    """

    section: str
    spec: ParamSpec
    element: int | None = None

    @property
    def name(self) -> str:
        """Return the parameter name in the file (the array's, for an element)."""
        return self.spec.name

    @property
    def label(self) -> str:
        """Return ``NAME`` or, for an element, ``NAME_i``."""
        return self.name if self.element is None else f'{self.name}_{self.element + 1}'

    @property
    def kind(self) -> str:
        """Return the value type (``double`` for an array element)."""
        return self.spec.kind if self.element is None else 'double'

    @property
    def qualified(self) -> str:
        """Return ``/section.label``."""
        return f'{self.section}.{self.label}'

    @property
    def column(self) -> str:
        """Return the CSV column name: the bare label unless it needs its section."""
        if resolve_param(self.label, strict=False) == self:
            return self.label
        return f'{self.section[1:]}.{self.label}'

    def check(self, value: object) -> ParamValue:
        """Return ``value`` validated against the schema, or raise ConfigError naming it."""
        if self.element is None:
            return self.spec.check(value, self.section)
        element_spec = dataclasses.replace(self.spec, name=self.label, kind='double', min_length=0)
        return element_spec.check(value, self.section)

    def overlaps(self, other: ParamRef) -> bool:
        """Return True if both refer to the same value (an array and one of its elements)."""
        return (self.section, self.name) == (other.section, other.name) and (
            self.element is None or other.element is None or self.element == other.element
        )


def _lookup(name: str, section: str | None) -> list[ParamRef]:
    found = [
        ParamRef(sec, spec)
        for sec, specs in SECTIONS.items()
        for spec in specs
        if spec.name == name and (section is None or sec == section)
    ]
    if found:
        return found
    match = re.fullmatch(r'(.+)_([0-9]+)', name)
    if match and int(match.group(2)) >= 1:
        return [
            ParamRef(sec, spec, int(match.group(2)) - 1)
            for sec, specs in SECTIONS.items()
            for spec in specs
            if spec.name == match.group(1)
            and spec.kind == 'double_array'
            and (section is None or sec == section)
        ]
    return []


def resolve_param(text: str, *, strict: bool = True) -> ParamRef | None:
    """
    Return the parameter named ``text`` (``NAME``, ``/plant.NAME``, ``controller.NAME``).

    ``NAME_i`` names element i (1-based) of a double array, e.g. ``gains_k_1``.
    :raises ConfigError: naming ``text`` if it is unknown, ambiguous or not sweepable (only if
        ``strict``; otherwise return None).
    """
    name = text.strip()
    section: str | None = None
    for sec in SECTIONS:
        for prefix in (sec + '.', sec[1:] + '.'):
            if name.startswith(prefix):
                section, name = sec, name[len(prefix) :]
    found = _lookup(name, section)
    if len(found) > 1:
        preferred = PREFERRED_SECTION.get(found[0].name)
        found = [r for r in found if r.section == preferred]
        if not found:
            if not strict:
                return None
            raise ConfigError(
                f'parameter {text!r} is in both /plant and /controller: write '
                f'/plant.{name} or /controller.{name}'
            )
    if not found:
        if not strict:
            return None
        import difflib

        known = sorted({s.name for specs in SECTIONS.values() for s in specs})
        close = difflib.get_close_matches(name, known, n=3)
        hint = f'; did you mean {" or ".join(close)}?' if close else ''
        raise ConfigError(
            f'unknown parameter {text!r}: not a /plant or /controller parameter '
            f'(`hyst params` lists them){hint}'
        )
    ref = found[0]
    if ref.kind not in SWEEPABLE_KINDS or (ref.kind == 'string' and ref.spec.choices is None):
        if not strict:
            return None
        raise ConfigError(f'parameter {ref.qualified} ({ref.kind}) cannot be swept')
    return ref


def param_at(text: str, where: str) -> ParamRef:
    """Return :func:`resolve_param` of ``text``; its ConfigError is prefixed with ``where``."""
    with prefixed(where):
        ref = resolve_param(text)
    assert ref is not None
    return ref


def base_value(base: RunConfig, param: ParamRef) -> ParamValue:
    """Return the value of ``param`` in the base configuration."""
    section = base.plant if param.section == '/plant' else base.controller
    value = section.value(param.name)
    if param.element is None:
        return value
    assert isinstance(value, tuple)
    if param.element >= len(value):
        raise ConfigError(
            f'parameter {param.qualified}: {param.section}.{param.name} has {len(value)} elements'
        )
    element: float = value[param.element]  # type: ignore[assignment]
    return element


@contextmanager
def prefixed(where: str) -> Iterator[None]:
    """Re-raise a ConfigError of the block as ``where: message`` (no chained traceback)."""
    try:
        yield
    except ConfigError as exc:
        raise ConfigError(f'{where}: {exc}') from None


def split_top_level(text: str, sep: str) -> list[str]:
    """Split ``text`` at ``sep`` outside brackets (``[5,5]`` stays whole)."""
    parts, depth, current = [], 0, ''
    for ch in text:
        if ch in '[(':
            depth += 1
        elif ch in '])':
            depth -= 1
        if ch == sep and depth == 0:
            parts.append(current)
            current = ''
        else:
            current += ch
    parts.append(current)
    return parts


def yaml_value(text: str, where: str) -> object:
    """
    Return the YAML value of ``text``, number strings as floats (:func:`floatish`).

    :raises ConfigError: ``where: 'text' is not a YAML value``.
    """
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise ConfigError(f'{where}: {text!r} is not a YAML value') from None
    return floatish(value)


def floatish(value: object) -> object:
    """Return YAML strings that are numbers to Python (``1e-3``: YAML 1.1 reads a string)."""
    if isinstance(value, list):
        return [floatish(v) for v in value]
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def as_numbers(value: object) -> tuple[float, ...] | float | None:
    """Return a number as a float, a non-empty list of numbers as a tuple, else None."""
    if isinstance(value, list):
        numbers = [
            float(v) for v in value if isinstance(v, (int, float)) and not isinstance(v, bool)
        ]
        return tuple(numbers) if value and len(numbers) == len(value) else None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    return None


def plain(value: object) -> Any:
    """Return tuples as lists (YAML and JSON friendly), everything else unchanged."""
    return list(value) if isinstance(value, tuple) else value
