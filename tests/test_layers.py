"""
The layer rule: which of the project's packages imports which, as docs/DEVELOPING.md draws it.

hyst_node_common imports none of the others; hyst_sim and adaptive_ctrl import only
hyst_node_common (never each other), so the simulator installs without the controller and the
controller without the simulator; hyst_lab, the experiment tools, imports all three.
"""

from __future__ import annotations

import re

from import_scan import (
    PACKAGES,
    project_imports,
    read_package_xml,
    REPO_ROOT,
    third_party_imports,
)
import pytest

LAYERS = {
    'hyst_node_common': set(),
    'hyst_sim': {'hyst_node_common'},
    'adaptive_ctrl': {'hyst_node_common'},
    'hyst_lab': {'hyst_node_common', 'hyst_sim', 'adaptive_ctrl'},
}
DEVELOPING = REPO_ROOT / 'docs' / 'DEVELOPING.md'


def documented_edges() -> set[tuple[str, str]]:
    """Return the ``a --> b`` edges of the mermaid block under '## Layers' in DEVELOPING.md."""
    text = DEVELOPING.read_text(encoding='utf-8')
    section = text.split('\n## Layers', 1)[1].split('\n## ', 1)[0]
    block = re.search(r'```mermaid\n(.*?)```', section, re.DOTALL)
    assert block is not None, 'docs/DEVELOPING.md: no mermaid diagram under ## Layers'
    return set(re.findall(r'^\s*(\w+)\s*-->\s*(\w+)\s*$', block.group(1), re.MULTILINE))


def test_layers_cover_every_package() -> None:
    assert set(LAYERS) == set(PACKAGES)
    assert 'adaptive_ctrl' not in LAYERS['hyst_sim']
    assert 'hyst_sim' not in LAYERS['adaptive_ctrl']


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_imports_follow_the_layers(pkg: str) -> None:
    assert project_imports(pkg) == LAYERS[pkg], (
        f'{pkg} imports {sorted(project_imports(pkg))}; the layer rule allows '
        f'{sorted(LAYERS[pkg])}'
    )


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_tests_follow_the_layers(pkg: str) -> None:
    imported = third_party_imports(pkg, 'test').keys() & set(PACKAGES)
    assert imported <= LAYERS[pkg], f'src/{pkg}/test imports {sorted(imported)}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_declares_the_layers(pkg: str) -> None:
    declared = read_package_xml(pkg).exec_depends & set(PACKAGES)
    assert declared == LAYERS[pkg]


def test_developing_md_draws_the_layers() -> None:
    expected = {(pkg, dep) for pkg, deps in LAYERS.items() for dep in deps}
    assert documented_edges() == expected
