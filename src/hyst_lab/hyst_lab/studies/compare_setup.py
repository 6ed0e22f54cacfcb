"""
The runs of a method-by-scenario comparison: scenarios, methods with their files, seeds.

A *scenario* (:class:`Scenario`) is a parameter file of ``config/scenarios/`` (or any file)
holding a ``/plant`` section only; :func:`scenario_config` lays it over a method's
configuration. A *method* (:class:`MethodSetup`) is a control method with its parameter file
(default: ``config/paper.yaml``, the paper's gains, with its method), the same on every
scenario. A *seed* ``s`` sets the plant's ``noise_seed`` to ``s`` and draws the plant
(:func:`seed_point`): seed 0 is the scenario's nominal plant, seed ``s >= 1`` one draw of
:data:`DRAW_PARAMS`, each uniform in ``x0 (1 +- spread)``
(:func:`hyst_lab.studies.points.sample_points` with ``n = 1`` and seed ``s``). The draw
depends on the seed alone, so every method and scenario meets the same plants and the same
noise for the same seed. :func:`build_runs` gives every run, validated.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any

from adaptive_ctrl.methods import aliases, BUILTIN_METHODS
from adaptive_ctrl.methods import method as method_record
from hyst_lab.offline.params import load_run_config, run_config_from_sections, RunConfig
from hyst_lab.studies.points import base_sections, build_configs, Point, sample_points
from hyst_lab.studies.refs import base_value, resolve_param
from hyst_node_common.param_file import default_param_file, load_param_file
from hyst_node_common.paramspec import ConfigError

# The scenarios in the order they are reported (others of the folder follow, sorted).
SCENARIO_ORDER = (
    'nominal',
    'encoder',
    'noise',
    'velocity_estimate',
    'delay',
    'friction',
    'payload_step',
    'drift',
    'realistic',
)
# The physical plant parameters drawn for seeds >= 1, and their relative spread.
DRAW_PARAMS = ('inertia_kg_m2', 'link_mass_kg', 'hysteresis_m', 'hysteresis_gamma', 'hysteresis_c')
DRAW_SPREAD = 0.1
# At most this many seeds: each is a run of every method on every scenario.
MAX_SEEDS = 10_000
# Every built-in method, by the name the CLI shows.
DEFAULT_METHODS = tuple(m.short_name for m in BUILTIN_METHODS)


def check_seeds(seeds: int) -> None:
    """Raise ConfigError unless ``1 <= seeds <= MAX_SEEDS``."""
    if seeds < 1:
        raise ConfigError(f'--seeds must be at least 1, got {seeds}')
    if seeds > MAX_SEEDS:
        raise ConfigError(f'--seeds must be at most {MAX_SEEDS}, got {seeds}')


@dataclass(frozen=True)
class Scenario:
    """A plant scenario: its name, file, one-line description and ``/plant`` values."""

    name: str
    path: Path
    description: str
    plant: Mapping[str, Any]


@dataclass(frozen=True)
class MethodSetup:
    """A method as compared: short name, full name, parameter file and its configuration."""

    label: str
    name: str
    source: str
    base: RunConfig


@dataclass(frozen=True)
class CompareRun:
    """One run of a comparison: which method, scenario and seed; its plant draw; its config."""

    method: str
    scenario: str
    seed: int
    point: Point
    cfg: RunConfig


def scenario_dir() -> Path:
    """Return the folder of the packaged scenarios (``config/scenarios/``)."""
    return default_param_file().parent / 'scenarios'


def known_scenarios() -> list[str]:
    """Return the names of the packaged scenarios, in :data:`SCENARIO_ORDER` first."""
    stems = {p.stem for p in scenario_dir().glob('*.yaml')}
    return [s for s in SCENARIO_ORDER if s in stems] + sorted(stems - set(SCENARIO_ORDER))


def load_scenario(path: Path, name: str | None = None) -> Scenario:
    """
    Return the scenario of a parameter file: its ``/plant`` section (nothing else).

    The description is the file's first line ``# Scenario NAME: TEXT`` (else empty).
    :raises ConfigError: for a missing file or a section other than ``/plant``.
    """
    if not path.is_file():
        raise ConfigError(f'scenario file {path} not found')
    sections = load_param_file(path)
    other = sorted(set(sections) - {'/plant'})
    if other:
        raise ConfigError(
            f'scenario file {path}: section {other[0]} (a scenario sets /plant parameters only)'
        )
    first = path.read_text(encoding='utf-8').splitlines()[:1]
    head = first[0].lstrip('# ').strip() if first and first[0].startswith('#') else ''
    description = head.partition(':')[2].strip() if head.startswith('Scenario ') else ''
    return Scenario(name or path.stem, path, description, dict(sections.get('/plant', {})))


def resolve_scenarios(spec: str | Sequence[str]) -> list[Scenario]:
    """
    Return the scenarios of ``--scenarios``: ``all``, or names and files, comma-separated.

    A name is a file of :func:`scenario_dir`; an entry ending in ``.yaml``/``.yml`` or holding
    a ``/`` is a file anywhere (named by its stem).
    :raises ConfigError: naming an unknown scenario, a missing file or a name given twice.
    """
    texts = [spec] if isinstance(spec, str) else list(spec)
    parts = [p.strip() for text in texts for p in text.split(',')]
    known = known_scenarios()
    out: list[Scenario] = []
    for part in parts:
        if not part:
            raise ConfigError('--scenarios: empty entry')
        if part == 'all':
            out.extend(load_scenario(scenario_dir() / f'{n}.yaml') for n in known)
        elif part.endswith(('.yaml', '.yml')) or '/' in part:
            out.append(load_scenario(Path(part)))
        elif part in known:
            out.append(load_scenario(scenario_dir() / f'{part}.yaml'))
        else:
            raise ConfigError(
                f'unknown scenario {part!r} (known: {", ".join(known)}, all, or a .yaml file)'
            )
    names = [s.name for s in out]
    for name in names:
        if names.count(name) > 1:
            raise ConfigError(f'--scenarios: scenario {name!r} given twice')
    return out


def method_setups(
    methods: Sequence[str], config_of: Sequence[tuple[str, Path]] = ()
) -> list[MethodSetup]:
    """
    Return each method with its parameter file (``config_of[method]``, else the defaults).

    Methods are named by any alias (``cf``); ``config_of`` holds ``(method, file)`` pairs,
    the method named the same way. A file that sets ``/controller.method`` must set this
    method.
    :raises ConfigError: for an unknown method, a method given twice, a file for a method not
        compared, a missing file or a file of another method.
    """
    by_name = aliases()
    known = ', '.join(sorted(by_name))
    names = []
    for m in methods:
        if m not in by_name:
            raise ConfigError(f'unknown method {m!r} (known: {known})')
        names.append(by_name[m])
    if len(set(names)) != len(names):
        raise ConfigError(f'--methods: a method given twice in {",".join(methods)}')
    files: dict[str, Path] = {}
    for key, given in config_of:
        path = Path(given)
        if key not in by_name:
            raise ConfigError(f'--config-of {key}={path}: unknown method {key!r} (known: {known})')
        if by_name[key] not in names:
            raise ConfigError(f'--config-of {key}={path}: method {key!r} is not in --methods')
        if by_name[key] in files:
            raise ConfigError(f'--config-of: method {key!r} given twice')
        if not path.is_file():
            raise ConfigError(f'--config-of {key}={path}: no such file')
        files[by_name[key]] = path
    out = []
    for name in names:
        file = files.get(name)
        if file is not None:
            declared = load_param_file(file).get('/controller', {}).get('method')
            if declared is not None and by_name.get(str(declared), declared) != name:
                raise ConfigError(
                    f'--config-of: {file} sets /controller.method = {declared!r}, not {name!r}'
                )
        base = load_run_config(file).with_method(name)
        source = str(file) if file is not None else str(default_param_file())
        out.append(MethodSetup(method_record(name).short_name, name, source, base))
    return out


def scenario_config(base: RunConfig, scenario: Scenario) -> RunConfig:
    """Return ``base`` with the scenario's ``/plant`` values laid over it (validated)."""
    sections = base_sections(base)
    sections['/plant'].update(scenario.plant)
    try:
        return run_config_from_sections(sections, f'{base.source} + {scenario.path}')
    except ConfigError as exc:
        raise ConfigError(f'scenario {scenario.name} ({scenario.path}): {exc}') from None


def seed_point(base: RunConfig, seed: int, spread: float = DRAW_SPREAD) -> Point:
    """
    Return the plant of seed ``seed`` as a point: ``noise_seed`` and :data:`DRAW_PARAMS`.

    Seed 0: the values of ``base`` (the nominal plant); seed ``s >= 1``: one draw
    ``sample_points(base, 1, s, spread, DRAW_PARAMS)``.
    """
    if seed < 0:
        raise ConfigError(f'seed must be >= 0, got {seed}')
    noise = resolve_param('noise_seed')
    assert noise is not None
    if seed == 0:
        refs = [resolve_param(n) for n in DRAW_PARAMS]
        point: Point = {r: base_value(base, r) for r in refs if r is not None}
    else:
        point = sample_points(base, 1, seed, spread, DRAW_PARAMS)[0]
    point[noise] = seed
    return point


def check_spread(spread: float) -> float:
    """Return the relative spread of the plant draws if in [0, 1); else raise ConfigError."""
    if not (math.isfinite(spread) and 0.0 <= spread < 1.0):
        raise ConfigError(f'--spread must be in [0, 1), got {spread}')
    return spread


def build_runs(
    setups: Sequence[MethodSetup],
    scenarios: Sequence[Scenario],
    seeds: int,
    spread: float = DRAW_SPREAD,
) -> list[CompareRun]:
    """
    Return every run, method by method, scenario by scenario, seed 0 .. ``seeds - 1``.

    :raises ConfigError: for ``seeds < 1``, a bad spread or an invalid run (named).
    """
    check_seeds(seeds)
    check_spread(spread)
    out: list[CompareRun] = []
    for setup in setups:
        for scenario in scenarios:
            base = scenario_config(setup.base, scenario)
            points = [seed_point(base, s, spread) for s in range(seeds)]
            try:
                cfgs = build_configs(base, points)
            except ConfigError as exc:
                raise ConfigError(f'{setup.label} on {scenario.name}: {exc}') from None
            out.extend(
                CompareRun(setup.label, scenario.name, s, p, c)
                for s, (p, c) in enumerate(zip(points, cfgs))
            )
    return out
