"""
Recorder configuration: the recorder node's frozen config, whose fields are its parameters.

Each field of :class:`RecorderConfig` is the one declaration of a parameter of hyst_lab's
``recorder`` node (``hyst_lab.ros.recorder_node``); the schema derived from them
(:data:`RECORDER_PARAMS`, in field order) declares its ROS 2 parameters with descriptors and is
read by ``hyst params``. It lives here, ROS-free, beside the recorder's node name and
parameter-file section, so that every tool that reads the nodes' schemas finds it. Defaults
live only in ``config/paper.yaml`` (section ``/recorder``). ``output_dir`` and ``topics`` must
be given; the string arrays may be left empty. The ``live_*`` parameters are the live view's
(``hyst_lab.live``: a Foxglove WebSocket server fed with what is recorded; ``live_port`` 0 =
none).
"""

from __future__ import annotations

from collections.abc import Sequence
import re
from typing import Final

from hyst_node_common.paramspec import ConfigError, node_config, NodeConfig, param
from hyst_node_common.topics import RECORDER_NODE_NAME

SECTION: Final = '/' + RECORDER_NODE_NAME
# The recorder's counts at close, JSON in the bag's custom data: per topic written, lost
# (skipped publisher sequence numbers) and first_sequence (of the first message taken);
# hyst run and hyst analyze read them (hyst_lab.analysis.realtime_verdict.bag_recording_losses).
RECORDING_STATS_KEY: Final = 'hyst.recording'
# The mode a run record states: that of the plant, or unknown (a bag that does not say).
RUN_MODES: Final = ('lockstep', 'realtime', 'unknown')
_TYPE_RE: Final = re.compile(r'^[A-Za-z0-9_]+/msg/[A-Za-z0-9_]+$')
# A live rate limit: messages per second of log time (above a recorded topic's rate: no limit).
LIVE_RATE_MIN_HZ: Final = 0.001
LIVE_RATE_MAX_HZ: Final = 1e6


def parse_topic_spec(spec: str) -> tuple[str, str | None]:
    """
    Split a ``topics`` entry 'name' or 'name:pkg/msg/Type' into (name, type or None).

    :raises ConfigError: on an empty name or a malformed type.
    """
    name, sep, type_name = spec.strip().partition(':')
    name = name.strip()
    if not name:
        raise ConfigError(f'topics entry {spec!r}: empty topic name')
    if not sep:
        return name, None
    type_name = type_name.strip()
    if not _TYPE_RE.match(type_name):
        raise ConfigError(f'topics entry {spec!r}: type must look like pkg/msg/Type')
    return name, type_name


def parse_custom_data(entries: Sequence[str]) -> dict[str, str]:
    """
    Parse ``custom_data`` entries 'key=value' into a dict (a later key wins).

    :raises ConfigError: naming an entry without '=' or with an empty key.
    """
    data: dict[str, str] = {}
    for entry in entries:
        key, sep, value = entry.partition('=')
        if not sep or not key:
            raise ConfigError(f'parameter custom_data: entry {entry!r} is not key=value')
        data[key] = value
    return data


def parse_rate_limits(entries: Sequence[str]) -> list[tuple[str, float]]:
    """
    Parse ``live_rate_limits`` entries 'topic=hz' into (topic as given, hz).

    :raises ConfigError: naming an entry without '=', with an empty topic, a topic given twice
        or a rate that is not a number in [LIVE_RATE_MIN_HZ, LIVE_RATE_MAX_HZ].
    """
    out: list[tuple[str, float]] = []
    for entry in entries:
        name, sep, text = entry.partition('=')
        name = name.strip()
        where = f'parameter live_rate_limits: entry {entry!r}'
        if not sep or not name:
            raise ConfigError(f'{where} is not topic=hz')
        try:
            rate = float(text)
        except ValueError:
            raise ConfigError(f'{where}: {text.strip()!r} is not a number of Hz') from None
        if not LIVE_RATE_MIN_HZ <= rate <= LIVE_RATE_MAX_HZ:  # NaN fails too
            raise ConfigError(
                f'{where}: the rate must be in [{LIVE_RATE_MIN_HZ:g}, {LIVE_RATE_MAX_HZ:g}] Hz'
            )
        if any(name == seen for seen, _ in out):
            raise ConfigError(f'{where}: {name} has a rate limit already')
        out.append((name, rate))
    return out


@node_config
class RecorderConfig(NodeConfig):
    """Validated recorder parameters, one field each (its spec: meaning, unit, range)."""

    SECTION = SECTION

    output_dir: str = param('string', 'bag directory to create (absent or empty); required')
    topics: tuple[str, ...] = param(
        'string_array', "topics: 'name' (type from the graph) or 'name:pkg/msg/Type'; required"
    )
    best_effort_topics: tuple[str, ...] = param(
        'string_array', 'topics subscribed best effort, not reliable'
    )
    custom_data: tuple[str, ...] = param(
        'string_array',
        "'key=value' entries of rosbag2 custom_data and of the MCAP record 'hyst_run'",
    )
    run_params_file: str = param(
        'string', "the run's ROS 2 parameter file: its run record goes into the bag's custom_data"
    )
    run_mode: str = param('string', 'mode of the run, stated in its run record', choices=RUN_MODES)
    qos_depth: int = param(
        'int', 'KEEP_LAST depth of the subscriptions', minimum=1, maximum=100000
    )
    expected_publishers: int = param(
        'int',
        'ready when every subscription has at least this many matched publishers',
        minimum=0,
        maximum=1000,
    )
    progress_period: float = param(
        'double',
        "seconds between 'recorder progress' log lines with the counters (0: off)",
        minimum=0.0,
        maximum=3600.0,
    )
    flush_interval_s: float = param(
        'double',
        'write the open chunk to the bag file and fsync it at least this often [s]: '
        'what a killed recorder loses at most',
        minimum=0.01,
        maximum=3600.0,
    )
    live_port: int = param(
        'int',
        'TCP port of the live view, a Foxglove WebSocket server on 127.0.0.1 fed with what is '
        'recorded (0: no live view)',
        minimum=0,
        maximum=65535,
    )
    live_rate_limits: tuple[str, ...] = param(
        'string_array',
        "'topic=hz' entries: the live view passes on at most hz messages per second of log "
        f'time of that recorded topic (hz in [{LIVE_RATE_MIN_HZ:g}, {LIVE_RATE_MAX_HZ:g}]; '
        'names as in topics, entries of topics not recorded ignored); the bag gets every '
        'message',
    )
    live_wait_client_s: float = param(
        'double',
        'with a live view: before subscribing to the topics, wait up to this long for a '
        'client to subscribe, so that it sees the run from its start [s] (0: do not wait)',
        minimum=0.0,
        maximum=3600.0,
    )

    def check_consistency(self, section: str = SECTION) -> None:
        """Check the required parameters and the entries' syntax; raise ConfigError."""
        if not self.output_dir:
            raise ConfigError('parameter output_dir is required (a bag directory path)')
        if not self.topics:
            raise ConfigError('parameter topics is required (a non-empty string array)')
        self.custom_data_mapping()
        self.topic_specs()
        self.rate_limits()
        if self.live_wait_client_s > 0.0 and not self.live_port:
            raise ConfigError(
                f'parameter {section}.live_wait_client_s = {self.live_wait_client_s!r} needs a '
                'live view (live_port > 0)'
            )

    def custom_data_mapping(self) -> dict[str, str]:
        """Return ``custom_data`` as a mapping."""
        return parse_custom_data(self.custom_data)

    def rate_limits(self) -> list[tuple[str, float]]:
        """Return (topic as given, hz) of every ``live_rate_limits`` entry."""
        return parse_rate_limits(self.live_rate_limits)

    def topic_specs(self) -> list[tuple[str, str | None]]:
        """Return (name as given, type or None) of every ``topics`` entry."""
        return [parse_topic_spec(spec) for spec in self.topics]


# The schema: the fields' specs, in field order.
RECORDER_PARAMS = RecorderConfig.PARAMS
