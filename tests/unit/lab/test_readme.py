"""The README and the docs it links: the parameter tables are the generated ones, links resolve."""

from __future__ import annotations

import os
from pathlib import Path
import re
import subprocess
import sys

from adaptive_ctrl.methods import EXTERNAL_METHODS, EXTERNAL_METHODS_ENV
from hyst_lab.docs import all_params_markdown

ROOT = Path(__file__).resolve().parents[3]
README = ROOT / 'README.md'
PARAMETERS = ROOT / 'docs' / 'parameters.md'
# The reference pages the README links (docs/DEVELOPING.md and docs/SPEC.md are not checked).
DOCS = tuple(
    ROOT / 'docs' / f'{name}.md'
    for name in (
        'parameters',
        'reference',
        'method',
        'performance',
        'ros',
        'real-arm',
        'realtime',
        'live-view',
        'architecture',
    )
)
# [text](target) in markdown, the target without a title; images too.
LINK = re.compile(r'\]\(([^)\s]+)\)')


def project_params_markdown() -> str:
    """Return the parameter tables of the project alone (no installed package's methods)."""
    if not EXTERNAL_METHODS:
        return all_params_markdown()
    env = {**os.environ, EXTERNAL_METHODS_ENV: '0'}
    done = subprocess.run(
        [sys.executable, '-m', 'hyst_lab.cli', 'params'],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return done.stdout


def test_parameter_tables_are_current() -> None:
    text = PARAMETERS.read_text(encoding='utf-8')
    begin, end = '<!-- params:begin -->\n', '<!-- params:end -->'
    embedded = text[text.index(begin) + len(begin) : text.index(end)]
    assert embedded == project_params_markdown(), (
        'docs/parameters.md parameter tables are stale: regenerate them from '
        f'`{EXTERNAL_METHODS_ENV}=0 hyst params`'
    )


def test_readme_links_the_parameter_tables() -> None:
    assert '](docs/parameters.md' in README.read_text(encoding='utf-8')


def test_readme_names_the_two_commands() -> None:
    text = README.read_text(encoding='utf-8')
    assert 'bash scripts/run.sh' in text and 'bash scripts/test.sh' in text
    ci = (README.parent / '.ci' / 'run').read_text(encoding='utf-8')
    assert 'scripts/test.sh' in ci


def slug(heading: str) -> str:
    """Return GitHub's anchor of a heading: lower case, punctuation dropped, spaces to -."""
    text = re.sub(r'[^\w\- ]', '', heading.strip().lower())
    return text.replace(' ', '-')


def anchors(page: Path) -> set[str]:
    """Return the anchors of the headings of a markdown page (outside code blocks)."""
    found, fenced = set(), False
    for line in page.read_text(encoding='utf-8').splitlines():
        if line.startswith('```'):
            fenced = not fenced
        elif not fenced and line.startswith('#'):
            found.add(slug(line.lstrip('#')))
    return found


def test_links_resolve() -> None:
    """Every relative link of the README and of its docs pages names a file, and the heading."""
    missing = []
    for page in (README, *DOCS):
        for target in LINK.findall(page.read_text(encoding='utf-8')):
            if re.match(r'[a-z]+:', target):
                continue
            path, _, anchor = target.partition('#')
            file = (page.parent / path) if path else page
            if not file.exists():
                missing.append(f'{page.relative_to(ROOT)}: {target}')
            elif anchor and file.suffix == '.md' and anchor not in anchors(file):
                missing.append(f'{page.relative_to(ROOT)}: {target} (no such heading)')
    assert not missing, 'broken links: ' + ', '.join(missing)
