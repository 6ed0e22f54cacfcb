"""
The layer rule: which of the project's packages imports which, as docs/DEVELOPING.md draws it.

hyst_node_common imports none of the others; hyst_sim and adaptive_ctrl import only
hyst_node_common (never each other), so the simulator installs without the controller and the
controller without the simulator; hyst_lab, the experiment tools, imports all three.

Inside hyst_lab, the sub-packages have a rule of their own (``HYST_LAB_LAYERS``, the table
under '## Layers' in DEVELOPING.md): which of them each may import, and which may import ROS
(rclpy, the message packages, or a module of the other packages that imports them at module
level). The offline loop, the studies, the bag layer and the analysis stay ROS-free; only
``ros`` and ``bench`` talk to ROS; ``cli`` may import everything.
"""

from __future__ import annotations

import ast
from pathlib import Path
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

LAB = REPO_ROOT / 'src' / 'hyst_lab' / 'hyst_lab'
# The parts of hyst_lab: 'hyst_lab' is its top level (__init__: the version; docs), every other
# key a sub-package. part -> (the parts it may import besides itself, whether it may load ROS:
# 'no', 'lazy' (only inside functions, so that e.g. `hyst sim` runs where rclpy is missing) or
# 'yes').
ALL = {
    'hyst_lab',
    'bag',
    'offline',
    'studies',
    'analysis',
    'identify',
    'live',
    'ros',
    'bench',
    'cli',
}
HYST_LAB_LAYERS: dict[str, tuple[set[str], str]] = {
    'hyst_lab': (set(), 'no'),
    'bag': ({'hyst_lab'}, 'no'),
    'offline': ({'hyst_lab'}, 'no'),
    'studies': ({'hyst_lab', 'offline'}, 'no'),
    'analysis': ({'hyst_lab', 'offline', 'bag'}, 'no'),
    'identify': ({'hyst_lab', 'offline', 'bag', 'analysis'}, 'no'),
    'live': ({'hyst_lab', 'bag'}, 'no'),
    'ros': ({'hyst_lab', 'offline', 'bag', 'analysis', 'live'}, 'yes'),
    'bench': ({'hyst_lab', 'offline', 'bag', 'analysis', 'live', 'ros'}, 'yes'),
    'cli': (ALL - {'cli'}, 'lazy'),
}
# Top-level modules that are ROS itself.
ROS_MODULES = {
    'rclpy',
    'rcl_interfaces',
    'builtin_interfaces',
    'std_msgs',
    'sensor_msgs',
    'rosgraph_msgs',
    'rosidl_runtime_py',
}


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


def _part(path: Path) -> str:
    """Return the part of hyst_lab that ``path`` (a file under LAB) belongs to."""
    rel = path.relative_to(LAB)
    return rel.parts[0] if len(rel.parts) > 1 else 'hyst_lab'


def _imported_modules(path: Path) -> list[tuple[str, int, bool]]:
    """
    Return (dotted module, line, at module level) for every import of one file.

    ``from a import b`` counts as an import of ``a.b`` (b may be a module); relative imports are
    resolved against the file's package.
    """
    tree = ast.parse(path.read_text(encoding='utf-8'), filename=str(path))
    src = REPO_ROOT / 'src'
    package = list(path.relative_to(src).with_suffix('').parts[1:-1])
    found: list[tuple[str, int, bool]] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, not inner) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ''
                if child.level:
                    up = package[: len(package) - child.level + 1]
                    base = '.'.join([*up, base] if base else up)
                found.extend((f'{base}.{a.name}', child.lineno, not inner) for a in child.names)
            visit(child, inner)

    visit(tree, False)
    return found


def _module_of(path: Path) -> str:
    parts = path.relative_to(REPO_ROOT / 'src').with_suffix('').parts[1:]
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _project_files() -> dict[str, Path]:
    """Return dotted module -> file for every module of the four packages."""
    return {
        _module_of(path): path
        for pkg in PACKAGES
        for path in sorted((REPO_ROOT / 'src' / pkg / pkg).rglob('*.py'))
    }


def _ros_modules() -> set[str]:
    """Return the project modules that load ROS at import (directly or through each other)."""
    files = _project_files()
    imports = {
        mod: [m for m, _, eager in _imported_modules(path) if eager] for mod, path in files.items()
    }

    def project_targets(names: list[str]) -> set[str]:
        # 'a.b.c' names module a.b.c, or attribute c of module a.b: keep the modules, and
        # every package on the way (importing a.b.c runs a/__init__ and a/b/__init__).
        out = set()
        for name in names:
            parts = name.split('.')
            out.update('.'.join(parts[:i]) for i in range(1, len(parts) + 1))
        return out & files.keys()

    ros = {m for m, names in imports.items() if {n.split('.')[0] for n in names} & ROS_MODULES}
    while True:
        more = {m for m, names in imports.items() if project_targets(names) & ros} - ros
        if not more:
            return ros
        ros |= more


def _target_part(name: str) -> str | None:
    """Return the part of hyst_lab that the imported dotted ``name`` is in (None: not hyst_lab)."""
    parts = name.split('.')
    if parts[0] != 'hyst_lab':
        return None
    if len(parts) > 1 and (LAB / parts[1]).is_dir():
        return parts[1]
    return 'hyst_lab'


def _lab_files() -> list[Path]:
    return sorted(LAB.rglob('*.py'))


def test_hyst_lab_layers_cover_every_part() -> None:
    subpackages = {p.name for p in LAB.iterdir() if (p / '__init__.py').is_file()}
    assert set(HYST_LAB_LAYERS) == subpackages | {'hyst_lab'}
    assert set(HYST_LAB_LAYERS) == ALL
    for part, (allowed, _) in HYST_LAB_LAYERS.items():
        assert allowed <= ALL - {part}, part
    # The top level keeps only a few modules (docs must stay hyst_lab.docs).
    assert sorted(p.name for p in LAB.glob('*.py')) == ['__init__.py', 'docs.py']


@pytest.mark.parametrize('part', sorted(HYST_LAB_LAYERS))
def test_hyst_lab_part_imports_follow_the_layers(part: str) -> None:
    allowed, ros_rule = HYST_LAB_LAYERS[part]
    ros_modules = _ros_modules()
    wrong: list[str] = []
    for path in _lab_files():
        if _part(path) != part:
            continue
        where = path.relative_to(REPO_ROOT)
        for name, line, eager in _imported_modules(path):
            target = _target_part(name)
            if target is not None and target != part and target not in allowed:
                wrong.append(f'{where}:{line}: {name} (hyst_lab part {target!r})')
            if ros_rule == 'yes' or (ros_rule == 'lazy' and not eager):
                continue
            if name.split('.')[0] in ROS_MODULES:
                wrong.append(f'{where}:{line}: {name} (ROS)')
            loads_ros = {'.'.join(name.split('.')[:i]) for i in range(1, name.count('.') + 2)}
            if loads_ros & ros_modules:
                wrong.append(
                    f'{where}:{line}: {name} (loads ROS: {sorted(loads_ros & ros_modules)})'
                )
    assert not wrong, f'hyst_lab.{part} breaks the layer rule of DEVELOPING.md:\n' + '\n'.join(
        wrong
    )


def test_the_hyst_lab_scan_sees_the_imports() -> None:
    ros_modules = _ros_modules()
    assert 'hyst_lab.ros.recorder_node' in ros_modules
    assert 'hyst_node_common.ros_runtime' in ros_modules
    assert 'hyst_lab.offline.simulate' not in ros_modules
    # The rule is not vacuous: the parts do import each other (lazily too, as cli does).
    cli = [
        n for path in _lab_files() if _part(path) == 'cli' for n, _, _ in _imported_modules(path)
    ]
    assert {_target_part(n) for n in cli} >= {'offline', 'analysis', 'ros', 'studies', 'bench'}


def documented_lab_layers() -> dict[str, tuple[set[str], str]]:
    """Return the table of hyst_lab's parts under '## Layers' in DEVELOPING.md."""
    text = DEVELOPING.read_text(encoding='utf-8')
    section = text.split('\n## Layers', 1)[1].split('\n## ', 1)[0]
    rows = re.findall(r'^\| `(\w+)/?` \| ([^|]*) \| (yes|no|lazy)\b[^|]*\|', section, re.MULTILINE)
    assert rows, 'docs/DEVELOPING.md: no table of hyst_lab parts under ## Layers'
    table = {}
    for part, may_import, ros in rows:
        names = set(re.findall(r'`(\w+)/?`', may_import))
        if may_import.strip() == 'all':
            names = ALL - {part}
        table[part] = (names, ros)
    return table


def test_developing_md_tabulates_the_hyst_lab_layers() -> None:
    assert documented_lab_layers() == HYST_LAB_LAYERS
