"""
What each package of ``src/`` imports and declares, read from its sources and package.xml.

Shared by ``test_declared_imports.py`` (imports vs. rosdep keys) and ``test_layers.py`` (which
of the project's packages imports which). Only the syntax is read: nothing is imported.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path
import sys
import xml.etree.ElementTree as ET

REPO_ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ('hyst_node_common', 'hyst_sim', 'adaptive_ctrl', 'hyst_lab')


@dataclass(frozen=True)
class ImportSite:
    """One import of a top-level module: where it is and whether it runs at module import."""

    module: str
    path: Path
    line: int
    lazy: bool  # inside a function (runs only when called)

    def where(self) -> str:
        """Return ``path:line`` relative to the repository."""
        return f'{self.path.relative_to(REPO_ROOT)}:{self.line}'


def _imports_of(path: Path) -> list[ImportSite]:
    """Return the absolute imports of one file (plus ``pytest.importorskip('name')`` calls)."""
    tree = ast.parse(path.read_text(encoding='utf-8'), filename=str(path))
    sites: list[ImportSite] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            names: list[str] = []
            if isinstance(child, ast.Import):
                names = [alias.name for alias in child.names]
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                names = [child.module]
            elif (
                isinstance(child, ast.Call)
                and isinstance(child.func, ast.Attribute)
                and child.func.attr == 'importorskip'
                and child.args
                and isinstance(child.args[0], ast.Constant)
                and isinstance(child.args[0].value, str)
            ):
                names = [child.args[0].value]
            for name in names:
                sites.append(ImportSite(name.split('.')[0], path, child.lineno, inner))
            visit(child, inner)

    visit(tree, False)
    return sites


def source_files(pkg: str, part: str) -> list[Path]:
    """Return the ``.py`` files of ``src/<pkg>/<part>`` (``part``: the package or ``test``)."""
    return sorted((REPO_ROOT / 'src' / pkg / part).rglob('*.py'))


def third_party_imports(pkg: str, part: str) -> dict[str, list[ImportSite]]:
    """Return module -> import sites of ``src/<pkg>/<part>``, less stdlib and ``pkg`` itself."""
    found: dict[str, list[ImportSite]] = {}
    for path in source_files(pkg, part):
        for site in _imports_of(path):
            if site.module in sys.stdlib_module_names or site.module in ('__future__', pkg):
                continue
            found.setdefault(site.module, []).append(site)
    return found


def project_imports(pkg: str) -> set[str]:
    """Return the other project packages that ``src/<pkg>/<pkg>`` imports."""
    return {m for m in third_party_imports(pkg, pkg) if m in PACKAGES}


@dataclass(frozen=True)
class PackageXml:
    """The dependencies of one package.xml and the text of its XML comments."""

    exec_depends: frozenset[str]
    test_depends: frozenset[str]
    comments: str


def read_package_xml(pkg: str) -> PackageXml:
    """Parse ``src/<pkg>/package.xml`` keeping its comments."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.parse(REPO_ROOT / 'src' / pkg / 'package.xml', parser=parser).getroot()

    def texts(tag: str) -> frozenset[str]:
        return frozenset((e.text or '').strip() for e in root.findall(tag))

    depends = texts('depend')
    comments = ' '.join(
        ' '.join((e.text or '').split()) for e in root.iter() if e.tag is ET.Comment
    )
    return PackageXml(
        exec_depends=depends | texts('exec_depend'),
        test_depends=depends | texts('test_depend'),
        comments=comments,
    )
