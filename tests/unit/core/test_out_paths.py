"""Output path checks (hyst_node_common.out_paths): known answers on a scratch folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from hyst_node_common.out_paths import check_new_folder, check_output_file
from hyst_node_common.paramspec import ConfigError


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """Return a folder with an empty folder, a full one and a regular file."""
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x.txt').write_text('x')
    (tmp_path / 'file').write_text('x')
    return tmp_path


def test_new_folder_accepted_and_not_created(tree: Path) -> None:
    assert check_new_folder(tree / 'a' / 'b', '--out') == tree / 'a' / 'b'
    assert not (tree / 'a').exists()
    assert check_new_folder(tree / 'empty', '--out') == tree / 'empty'
    assert check_new_folder(tree / 'full', '--figures', empty=False) == tree / 'full'


def test_relative_folder_made_absolute(tree: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tree)
    assert check_new_folder(Path('new'), '--out') == tree / 'new'


@pytest.mark.parametrize(
    ('relative', 'message'),
    [
        ('full', '--out {p}/full exists and is not empty'),
        ('file', '--out {p}/file exists and is not a folder'),
        ('file/sub', '--out {p}/file/sub: {p}/file is not a folder'),
        ('file/sub/deeper', '--out {p}/file/sub/deeper: {p}/file is not a folder'),
    ],
)
def test_bad_folder_named(tree: Path, relative: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        check_new_folder(tree / relative, '--out')
    assert str(info.value) == message.format(p=tree)


def test_existing_file_is_not_a_folder_even_when_not_empty_is_allowed(tree: Path) -> None:
    with pytest.raises(ConfigError, match='exists and is not a folder'):
        check_new_folder(tree / 'file', '--figures', empty=False)


def test_output_file(tree: Path) -> None:
    assert check_output_file(tree / 'new.yaml', '--out') == tree / 'new.yaml'
    assert check_output_file(tree / 'file', '--out') == tree / 'file'  # replaced
    assert check_output_file(tree / 'a' / 'b' / 'new.png', '--figure') == tree / 'a/b/new.png'
    assert not (tree / 'a').exists() and not (tree / 'new.yaml').exists()


@pytest.mark.parametrize(
    ('relative', 'message'),
    [
        ('empty', '--out {p}/empty is a folder, not a file'),
        ('file/x.yaml', '--out {p}/file/x.yaml: {p}/file is not a folder'),
        ('file/a/x.yaml', '--out {p}/file/a/x.yaml: {p}/file is not a folder'),
    ],
)
def test_bad_output_file_named(tree: Path, relative: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        check_output_file(tree / relative, '--out')
    assert str(info.value) == message.format(p=tree)


def test_not_writable_named(tree: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Root may write anywhere, so the permission answer is replaced: as a user's would be.
    monkeypatch.setattr('hyst_node_common.out_paths.os.access', lambda *_: False)
    with pytest.raises(ConfigError) as info:
        check_new_folder(tree / 'new', '--out')
    assert str(info.value) == f'--out {tree}/new: {tree} is not writable'
    with pytest.raises(ConfigError, match=f'--out {tree}/empty is not writable'):
        check_new_folder(tree / 'empty', '--out')
    with pytest.raises(ConfigError, match=f'--out {tree}/file is not writable'):
        check_output_file(tree / 'file', '--out')
