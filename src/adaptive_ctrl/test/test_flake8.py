"""ament_flake8 over the package (run by ``colcon test``; skipped where ament_flake8 is absent)."""

import configparser
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1]
# The project's own packages: flake8-import-order (google style) keeps them in a group of their
# own after the third-party imports, as ruff's isort settings in pyproject.toml do.
FIRST_PARTY = 'hyst_node_common,hyst_sim,adaptive_ctrl,hyst_lab'


def test_flake8(tmp_path: Path) -> None:
    """Check the package's code with ament's flake8 configuration."""
    main = pytest.importorskip(
        'ament_flake8.main', reason='ament_flake8 is not installed (ros-jazzy-ament-flake8)'
    )
    config = configparser.ConfigParser()
    config.read(Path(main.__file__).parent / 'configuration' / 'ament_flake8.ini')
    config['flake8']['application-import-names'] = FIRST_PARTY
    # ruff format (enforced by the test command) spaces complex slices as PEP 8 asks
    # (``a[i + 1 : j]``), which pycodestyle's E203 flags: the known formatter conflict.
    ignored = config['flake8'].get('extend-ignore', '')
    config['flake8']['extend-ignore'] = ','.join(c for c in (ignored, 'E203') if c)
    config_file = tmp_path / 'flake8.ini'
    with config_file.open('w') as f:
        config.write(f)
    paths = [str(PACKAGE_DIR / name) for name in ('adaptive_ctrl', 'test', 'setup.py')]
    rc, errors = main.main_with_errors(argv=['--config', str(config_file), *paths])
    assert rc == 0, f'found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
