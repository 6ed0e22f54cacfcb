"""The README's parameter tables are the ones generated from the schemas and defaults."""

from __future__ import annotations

from pathlib import Path

from hyst_lab.docs import all_params_markdown

README = Path(__file__).resolve().parents[2] / 'README.md'


def test_readme_parameter_tables_are_current() -> None:
    text = README.read_text(encoding='utf-8')
    begin, end = '<!-- params:begin -->\n', '<!-- params:end -->'
    embedded = text[text.index(begin) + len(begin) : text.index(end)]
    assert embedded == all_params_markdown(), (
        'README parameter tables are stale: regenerate them from `hyst params`'
    )


def test_readme_names_the_two_commands() -> None:
    text = README.read_text(encoding='utf-8')
    assert 'bash scripts/run.sh' in text and 'bash scripts/test.sh' in text
    ci = (README.parent / '.ci' / 'run').read_text(encoding='utf-8')
    assert 'scripts/test.sh' in ci
