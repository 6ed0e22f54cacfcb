"""The recorder's live-view parameters without ROS: rate limits, their defaults, their checks."""

from __future__ import annotations

from typing import Any

import pytest

from hyst_lab.live import rate_limits_for
from hyst_node_common.param_file import default_param_file, load_param_file, node_section
from hyst_node_common.paramspec import ConfigError
from hyst_node_common.recorder_config import parse_rate_limits, RecorderConfig, SECTION


def packaged(**changes: Any) -> dict[str, Any]:
    """Return the packaged /recorder defaults with the required parameters and ``changes``."""
    params = dict(node_section(load_param_file(default_param_file()), SECTION))
    params.update(output_dir='/tmp/bag', topics=['joint_states'], **changes)
    return params


def test_the_packaged_defaults_have_no_live_view_and_limit_the_fast_topics() -> None:
    cfg = RecorderConfig.from_params(packaged())
    assert cfg.live_port == 0 and cfg.live_wait_client_s == 0.0
    assert cfg.rate_limits() == [
        ('joint_states', 100.0),
        ('effort_controller/commands', 100.0),
        ('controller/controller_state', 100.0),
        ('plant/true_state', 100.0),
        ('/clock', 10.0),
    ]


def test_rate_limit_entries_parse() -> None:
    assert parse_rate_limits([' a = 5 ', '/b=0.5', 'c/d=1e3']) == [
        ('a', 5.0),
        ('/b', 0.5),
        ('c/d', 1000.0),
    ]
    assert parse_rate_limits([]) == []


@pytest.mark.parametrize(
    ('entry', 'message'),
    [
        ('a', "entry 'a' is not topic=hz"),
        ('=5', "entry '=5' is not topic=hz"),
        ('a=fast', "'fast' is not a number of Hz"),
        ('a=0', r'the rate must be in \[0.001, 1e\+06\] Hz'),
        ('a=-1', 'the rate must be in'),
        ('a=nan', 'the rate must be in'),
        ('a=inf', 'the rate must be in'),
    ],
)
def test_bad_rate_limits_are_named(entry: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        RecorderConfig.from_params(packaged(live_rate_limits=[entry]))


def test_a_topic_limited_twice_is_refused() -> None:
    with pytest.raises(ConfigError, match="'a=2': a has a rate limit already"):
        parse_rate_limits(['a=1', 'a=2'])


def test_live_parameters_are_checked() -> None:
    with pytest.raises(ConfigError, match='live_port = 70000 is invalid'):
        RecorderConfig.from_params(packaged(live_port=70000))
    with pytest.raises(ConfigError, match='live_wait_client_s = 5.0 needs a live view'):
        RecorderConfig.from_params(packaged(live_wait_client_s=5.0))
    cfg = RecorderConfig.from_params(packaged(live_port=8765, live_wait_client_s=5.0))
    assert (cfg.live_port, cfg.live_wait_client_s) == (8765, 5.0)


def test_rate_limits_name_a_bags_topics_as_the_recorder_resolves_them() -> None:
    limits = [('joint_states', 100.0), ('/clock', 10.0), ('controller/controller_state', 50.0)]
    topics = [
        '/joint_states',
        '/arm1/joint_states',
        '/clock',
        '/arm1/clock',
        '/controller/controller_state',
        '/my_joint_states',
        '/diagnostics',
    ]
    assert rate_limits_for(limits, topics) == {
        '/joint_states': 100.0,
        '/arm1/joint_states': 100.0,
        '/clock': 10.0,
        '/controller/controller_state': 50.0,
    }
    assert rate_limits_for([], topics) == {}
