"""
Checks of output paths before anything runs: a folder to create, a file to write.

The tools write bags, tables, figures and parameter files. A path that cannot be written (a
regular file where a folder is wanted, a folder on the way that is a file, a folder that is not
writable) is refused up front with a :class:`ConfigError` that names the option and the path,
before a node starts or a run is spent; nothing is created by the checks.
"""

from __future__ import annotations

import os
from pathlib import Path

from hyst_node_common.paramspec import ConfigError


def _nearest_existing(path: Path) -> Path:
    """Return ``path`` or its nearest ancestor that exists (``path`` is absolute)."""
    for candidate in (path, *path.parents):
        if candidate.exists() or candidate.is_symlink():
            return candidate
    return Path(path.anchor)  # pragma: no cover - the root always exists


def _check_creatable(path: Path, what: str, missing: Path) -> None:
    """Raise ConfigError (about ``path``) unless ``missing`` can be made under its ancestor."""
    base = _nearest_existing(missing)
    if not base.is_dir():
        raise ConfigError(f'{what} {path}: {base} is not a folder')
    if not os.access(base, os.W_OK | os.X_OK):
        raise ConfigError(f'{what} {path}: {base} is not writable')


def check_new_folder(path: Path, what: str, *, empty: bool = True) -> Path:
    """
    Return ``path`` (absolute) if it can be an output folder; it is not created.

    ``path`` may be missing with a writable folder above it, or exist as a folder (an empty one
    if ``empty``).
    :param what: the option or argument that gave the path, for the error (e.g. ``--out``).
    :param empty: refuse an existing folder that holds anything (a run's output folder).
    :raises ConfigError: naming ``what``, the path and the problem.
    """
    path = path.expanduser().absolute()
    if path.exists():
        if not path.is_dir():
            raise ConfigError(f'{what} {path} exists and is not a folder')
        if empty and any(path.iterdir()):
            raise ConfigError(f'{what} {path} exists and is not empty')
        if not os.access(path, os.W_OK | os.X_OK):
            raise ConfigError(f'{what} {path} is not writable')
        return path
    _check_creatable(path, what, path)
    return path


def check_output_file(path: Path, what: str) -> Path:
    """
    Return ``path`` (absolute) if a file can be written there (created or replaced).

    :param what: the option that gave the path, for the error (e.g. ``--figure``).
    :raises ConfigError: naming ``what``, the path and the problem.
    """
    path = path.expanduser().absolute()
    if path.is_dir():
        raise ConfigError(f'{what} {path} is a folder, not a file')
    if path.exists():
        if not os.access(path, os.W_OK):
            raise ConfigError(f'{what} {path} is not writable')
        return path
    _check_creatable(path, what, path.parent)
    return path
