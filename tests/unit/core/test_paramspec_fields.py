"""Config fields that declare their parameters: the schema derived from them, and its checks."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields, FrozenInstanceError, MISSING
import inspect

import pytest

from adaptive_ctrl.config import CONTROLLER_PARAMS, ControllerConfig
from hyst_node_common.node_params import (
    DIAGNOSTICS_PERIOD_PARAM,
    QOS_DEPTH_PARAM,
    REALTIME_INPUT_DEPTH_PARAM,
    realtime_loop_params,
)
from hyst_node_common.paramspec import (
    ConfigError,
    node_config,
    NodeConfig,
    param,
    param_group,
    param_of,
    param_spec,
    ParamSpec,
    ParamValue,
    parse_interval,
)
from hyst_node_common.recorder_config import RECORDER_PARAMS, RecorderConfig
from hyst_sim.config import PLANT_PARAMS, PlantConfig

CONFIGS = [
    (ControllerConfig, CONTROLLER_PARAMS),
    (PlantConfig, PLANT_PARAMS),
    (RecorderConfig, RECORDER_PARAMS),
]
SHARED = ParamSpec('shared', 'int', 'a spec two configs share', minimum=0)


@pytest.mark.parametrize('config, schema', CONFIGS, ids=lambda c: getattr(c, '__name__', ''))
def test_schema_is_the_fields_specs_in_order(
    config: type[NodeConfig], schema: tuple[ParamSpec, ...]
) -> None:
    assert config.PARAMS is schema
    group = [s.name for s in config.GROUP_PARAMS]
    names = [n for f in fields(config) for n in (group if f.name == 'law_params' else [f.name])]
    assert [s.name for s in schema] == names
    assert all(isinstance(s, ParamSpec) for s in schema)
    # every field is a required constructor argument, none has a default
    assert all(f.default is MISSING and f.default_factory is MISSING for f in fields(config))
    signature = inspect.signature(config)
    assert list(signature.parameters) == [f.name for f in fields(config)]
    assert all(p.default is inspect.Parameter.empty for p in signature.parameters.values())
    with pytest.raises(TypeError, match='missing'):
        config()


def test_shared_specs_are_the_node_params_ones() -> None:
    for config, mode, job in (
        (PlantConfig, 'realtime', 'integrate'),
        (ControllerConfig, 'real time', 'run the control loop'),
    ):
        by_name = {s.name: s for s in config.PARAMS}
        for spec in (
            QOS_DEPTH_PARAM,
            REALTIME_INPUT_DEPTH_PARAM,
            DIAGNOSTICS_PERIOD_PARAM,
            *realtime_loop_params(mode, job),
        ):
            assert by_name[spec.name] == spec


def test_a_spec_is_named_after_its_field() -> None:
    @node_config
    class Small(NodeConfig):
        SECTION = '/small'

        rate_hz: float = param('double', 'a rate [Hz]', minimum=0.0, exclusive_minimum=True)
        shared: int = param_of(SHARED)
        names: tuple[str, ...] = param('string_array', 'some names', min_length=1)
        live: bool = param_of(ParamSpec('', 'bool', 'from a helper', read_only=False))

    assert Small.PARAMS == (
        ParamSpec('rate_hz', 'double', 'a rate [Hz]', minimum=0.0, exclusive_minimum=True),
        SHARED,
        ParamSpec('names', 'string_array', 'some names', min_length=1),
        ParamSpec('live', 'bool', 'from a helper', read_only=False),
    )
    cfg = Small.from_params({'rate_hz': 2, 'shared': 1, 'names': ['a'], 'live': True})
    assert cfg == Small(2.0, 1, ('a',), True)
    assert cfg.to_params() == {'rate_hz': 2.0, 'shared': 1, 'names': ['a'], 'live': True}
    with pytest.raises(FrozenInstanceError):
        cfg.rate_hz = 3.0  # type: ignore[misc]
    with pytest.raises(ConfigError, match=r'parameter /small.rate_hz = 0 is invalid'):
        cfg.replace({'rate_hz': 0})


def test_a_group_field_holds_the_group_params_in_its_place() -> None:
    extra = (SHARED, ParamSpec('gain', 'double', 'a gain', minimum=0.0, read_only=False))

    @node_config
    class Grouped(NodeConfig):
        SECTION = '/grouped'
        GROUP_PARAMS = extra

        first: float = param('double', 'the first')
        group: Mapping[str, ParamValue] = param_group()
        last: str = param('string', 'the last')

    assert [s.name for s in Grouped.PARAMS] == ['first', 'shared', 'gain', 'last']
    cfg = Grouped.from_params({'first': 1.0, 'shared': 2, 'gain': 3, 'last': 'x'})
    assert dict(cfg.group) == {'shared': 2, 'gain': 3.0}
    assert (cfg.value('first'), cfg.value('shared'), cfg.number('gain')) == (1.0, 2, 3.0)
    assert cfg.to_params() == {'first': 1.0, 'shared': 2, 'gain': 3.0, 'last': 'x'}
    assert cfg.replace({'gain': 4.0}).number('gain') == 4.0
    with pytest.raises(TypeError, match='parameter shared = 2 is not a double'):
        cfg.number('shared')
    with pytest.raises(KeyError, match="Grouped has no parameter 'other'"):
        cfg.value('other')
    with pytest.raises(ConfigError, match=r'parameter /grouped.gain = -1.0 is invalid'):
        cfg.replace({'gain': -1.0})
    with pytest.raises(TypeError):
        cfg.group['gain'] = 5.0  # type: ignore[index]  # read-only


def test_a_group_without_its_field_or_a_name_twice_is_refused() -> None:
    with pytest.raises(TypeError, match=r'^Lost: one param_group\(\) field holds GROUP_PARAMS'):

        @node_config
        class Lost(NodeConfig):
            SECTION = '/lost'
            GROUP_PARAMS = (SHARED,)

            first: float = param('double', 'the first')

    with pytest.raises(TypeError, match=r'^Clash: parameter shared is declared twice$'):

        @node_config
        class Clash(NodeConfig):
            SECTION = '/clash'
            GROUP_PARAMS = (SHARED,)

            shared: int = param_of(SHARED)
            group: Mapping[str, ParamValue] = param_group()


def test_a_field_without_a_spec_is_refused() -> None:
    with pytest.raises(
        TypeError,
        match=r'^Bare.count declares no parameter: give it param\(\.\.\.\) or param_of\(\.\.\.\)$',
    ):

        @node_config
        class Bare(NodeConfig):
            SECTION = '/bare'

            rate_hz: float = param('double', 'a rate')
            count: int


def test_a_spec_of_another_name_is_refused() -> None:
    with pytest.raises(TypeError, match=r'^Other.count is given the spec of parameter shared$'):

        @node_config
        class Other(NodeConfig):
            SECTION = '/other'

            count: int = param_of(SHARED)


@pytest.mark.parametrize(
    'kind, message',
    [
        ('int', 'Typed.value is of type float; a int parameter is of type int'),
        (
            'double_array',
            r'Typed.value is of type float; a double_array parameter is of type '
            r'tuple\[float, \.\.\.\]',
        ),
    ],
)
def test_a_field_of_another_type_than_its_kind_is_refused(kind: str, message: str) -> None:
    with pytest.raises(TypeError, match=f'^{message}$'):

        @node_config
        class Typed(NodeConfig):
            SECTION = '/typed'

            value: float = param(kind, 'a value')  # type: ignore[arg-type]


def test_a_schema_beside_the_fields_is_refused() -> None:
    with pytest.raises(TypeError, match='Twice sets PARAMS: node_config derives it'):

        @node_config
        class Twice(NodeConfig):
            PARAMS = (SHARED,)
            SECTION = '/twice'

            shared: int = param_of(SHARED)


@pytest.mark.parametrize(
    'text, kind, bounds',
    [
        ('(0, 1]', 'double', (0.0, 1.0, True)),
        ('[-1e3, 1e3]', 'double_array', (-1000.0, 1000.0, False)),
        ('[1, 1e6]', 'int', (1, 1000000, False)),
        ('[0, inf)', 'double', (0.0, None, False)),
        ('(-inf, 2]', 'int', (None, 2, False)),
        (f'[0, {2**62 + 1}]', 'int', (0, 2**62 + 1, False)),
    ],
)
def test_an_interval_gives_the_bounds(text: str, kind: str, bounds: tuple[object, ...]) -> None:
    parsed = parse_interval(text, kind)  # type: ignore[arg-type]
    assert parsed == bounds
    assert [type(b) for b in parsed] == [type(b) for b in bounds]


@pytest.mark.parametrize(
    'text, kind, message',
    [
        ('0, 1', 'double', "malformed interval '0, 1' of a double parameter: expected one like"),
        ('[0, 1]', 'string', 'of a string parameter'),
        ('[a, 1]', 'double', 'its bounds are not numbers'),
        ('[1, 1]', 'double', r'need lower bound < upper bound'),
        ('[0, nan]', 'double', r'need lower bound < upper bound'),
        ('[-inf, 1]', 'double', r'write \(-inf for no lower bound'),
        ('(0, 1)', 'double', 'an exclusive maximum is not supported'),
        ('[0, inf]', 'double', 'or with inf'),
        ('[0.5, 2]', 'int', 'bounds of an int are whole numbers'),
    ],
)
def test_a_malformed_interval_is_refused(text: str, kind: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_interval(text, kind)  # type: ignore[arg-type]


def test_a_field_states_its_range_as_an_interval() -> None:
    @node_config
    class Ranged(NodeConfig):
        SECTION = '/ranged'

        gain: float = param('double', 'a gain', '(0, 1e4]', live=True)
        count: int = param('int', 'a count', '[1, 100]')

    assert Ranged.PARAMS == (
        ParamSpec('gain', 'double', 'a gain', 0.0, 1e4, exclusive_minimum=True, read_only=False),
        ParamSpec('count', 'int', 'a count', minimum=1, maximum=100),
    )
    assert param_spec('n', 'int', 'a count', '[1, inf)') == ParamSpec('n', 'int', 'a count', 1)
    with pytest.raises(ValueError, match="interval '.0, 1.' given with minimum, maximum too"):
        param('double', 'a gain', '[0, 1]', maximum=2.0)
