"""
The registry of the control methods (adaptive_ctrl.methods) and what derives from it.

Every method resolves by its name and its aliases, an unknown name is refused naming the
accepted ones, and the lists the parameter schema, the CLI and the launch files offer are the
registry's in its order. No module of src/ but a method's own (its record and law) spells its
name in a string constant (docstrings aside): the others import the constants or look the method
up.

The registry is the built-in methods, then those of installed packages (the entry points of
``hyst.methods``; in the project venv the example examples/hyst_pd_gravity): the literal
expectations below are the built-in ones, followed by whatever is installed
(tests/unit/core/test_external_method.py tests the loading).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import importlib
from pathlib import Path
import re

from oracle import controllers
import pytest

from adaptive_ctrl import config, methods
from adaptive_ctrl.controller import Controller
from adaptive_ctrl.laws import check_law, law_module
from adaptive_ctrl.methods import (
    aliases,
    BUILTIN_METHODS,
    EXTERNAL_METHODS,
    method,
    method_names,
    METHODS,
    PROPOSED,
    short_names,
    word_list,
)
from hyst_lab.cli import options
from hyst_lab.offline.params import load_run_config
from hyst_node_common.paramspec import ConfigError

REPO = Path(__file__).resolve().parents[3]
SRC = REPO / 'src'
LAWS = SRC / 'adaptive_ctrl' / 'adaptive_ctrl' / 'laws'
# Every name a method is selected by, and the one module that spells it: its record's.
OWNERS = {
    'command_filter': LAWS / 'command_filter.py',
    'cf': LAWS / 'command_filter.py',
    'dsc': LAWS / 'dsc.py',
    'pid': LAWS / 'pid.py',
}
NAMES = tuple(OWNERS)
# A name as a word of a longer text: not part of an identifier such as pid_kp or dsc_filter,
# nor the last part of a module's dotted name.
NAME_WORD = re.compile(r'(?<![\w.])(?:' + '|'.join(NAMES) + r')(?!\w)')
# The installed packages' methods, after the built-in ones: their names and their short names.
EXTRA_NAMES = tuple(m.name for m in EXTERNAL_METHODS)
EXTRA_SHORT = tuple(m.short_name for m in EXTERNAL_METHODS)


def test_the_registry_order_and_names() -> None:
    assert METHODS == BUILTIN_METHODS + EXTERNAL_METHODS
    assert method_names() == ('command_filter', 'dsc', 'pid', *EXTRA_NAMES)
    assert short_names() == ('cf', 'dsc', 'pid', *EXTRA_SHORT)
    assert aliases() == {
        'cf': 'command_filter',
        'command_filter': 'command_filter',
        'dsc': 'dsc',
        'pid': 'pid',
    } | {n: m.name for m in EXTERNAL_METHODS for n in m.names}
    assert {n for m in BUILTIN_METHODS for n in m.names} == set(NAMES)
    assert methods.BY_NAME == {m.name: m for m in METHODS}
    assert (methods.COMMAND_FILTER, methods.DSC, methods.PID) == method_names()[:3]


@pytest.mark.parametrize('m', METHODS, ids=lambda m: m.name)
def test_every_method_resolves_by_name_and_alias(m: methods.Method) -> None:
    assert method(m.name) is m
    for alias in m.aliases:
        assert method(alias) is m
    assert m.names == (*m.aliases, m.name)
    assert all(aliases()[n] == m.name for n in m.names)


@pytest.mark.parametrize('name', ['lqr', '', 'CF', ' cf', 'cf,dsc', 'command filter'])
def test_an_unknown_name_is_refused_naming_the_accepted_ones(name: str) -> None:
    with pytest.raises(ValueError) as info:
        method(name)
    accepted = ', '.join(('cf', 'command_filter', 'dsc', 'pid'))
    accepted += ''.join(f', {n}' for m in EXTERNAL_METHODS for n in m.names)
    assert str(info.value) == f'unknown method {name!r} (accepted: {accepted})'


def test_a_method_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        METHODS[0].name = 'other'


def test_the_paper_compares_the_proposed_method_with_one_baseline() -> None:
    assert [m.name for m in METHODS if m.proposed] == [methods.PROPOSED] == ['command_filter']
    assert methods.PAPER_METHODS == (methods.PROPOSED, methods.BASELINE)
    assert methods.PAPER_METHODS == ('command_filter', 'dsc')
    assert [m.name for m in METHODS if not m.in_paper] == ['pid', *EXTRA_NAMES]


def test_word_list() -> None:
    assert word_list([]) == ''
    assert word_list(['a']) == 'a'
    assert word_list(iter(['a', 'b'])) == 'a or b'
    assert word_list(['a', 'b', 'c']) == 'a, b or c'


def test_the_parameter_schema_offers_the_registry() -> None:
    assert config.METHODS == method_names()
    (spec,) = [p for p in config.CONTROLLER_PARAMS if p.name == 'method']
    assert spec.choices == method_names()
    builtin = [
        'command_filter (the paper)',
        'dsc (baseline [20], a reconstruction)',
        'pid (baseline: PID on e_1 with conditional-integration anti-windup)',
    ]
    extra = [f'{m.name} ({m.summary})' for m in EXTERNAL_METHODS]
    assert spec.description == 'control method: ' + word_list(builtin + extra)
    if not extra:
        assert spec.description == (
            'control method: command_filter (the paper), dsc (baseline [20], a reconstruction) '
            'or pid (baseline: PID on e_1 with conditional-integration anti-windup)'
        )


def test_each_method_s_law_module_is_a_law_and_the_oracle_covers_it() -> None:
    assert tuple(controllers.FIELD_LAYOUTS) == tuple(m.name for m in BUILTIN_METHODS)
    for m in METHODS:
        law = law_module(m.name)
        assert law.__name__ == m.law
        assert Controller(load_run_config().with_method(m.name).controller).law is law
    for m in BUILTIN_METHODS:  # an installed package's method has no readable oracle here
        assert controllers.controller_class(m.name).method == m.name
    assert law_module('cf') is law_module(PROPOSED)
    for m in METHODS:  # the record the registry read from the source is the one the law builds
        assert law_module(m.name).METHOD == m
    with pytest.raises(ValueError, match="^unknown method 'lqr'"):
        law_module('lqr')


def test_a_module_that_is_not_a_law_is_refused_naming_what_it_lacks() -> None:
    with pytest.raises(ValueError, match='law module adaptive_ctrl.laws.common lacks'):
        check_law(importlib.import_module('adaptive_ctrl.laws.common'))


def test_the_cli_method_choices_are_the_registry_s() -> None:
    assert options.methods(None) == ['command_filter', 'dsc']
    assert options.methods([','.join(short_names())]) == list(config.METHODS)
    assert options.methods(list(aliases())) == list(aliases().values())
    shown = ', '.join(('cf', 'dsc', 'pid', *EXTRA_SHORT))
    with pytest.raises(ConfigError, match=rf"^unknown method 'lqr' \({shown}\)$"):
        options.methods(['cf,lqr'])
    parser = argparse.ArgumentParser()
    options.add_method(parser)
    (action,) = [a for a in parser._actions if a.dest == 'method']
    baselines = word_list(('dsc', 'pid', *EXTRA_SHORT))
    example = ','.join(('cf', 'dsc', 'pid', *EXTRA_SHORT))
    assert action.help == (
        f'cf (proposed), {baselines} (baselines), comma-separated, e.g. {example} '
        '(default: cf,dsc)'
    )


def test_the_launch_method_choices_are_the_registry_s() -> None:
    launch_args = pytest.importorskip('hyst_lab.ros.launch_args')
    (arg,) = [a for a in launch_args.ARGUMENTS if a.name == 'method']
    assert arg.choices == tuple(aliases())
    assert arg.default == 'cf'
    baselines = word_list(('dsc', 'pid', *EXTRA_SHORT))
    assert arg.description == (
        f'controller method: cf (= command_filter, the proposed one), {baselines} (the baselines)'
    )


def test_the_default_tune_bounds_parse_for_every_method() -> None:
    from hyst_lab.studies import points, tune

    assert tune.DEFAULT_BOUNDS == {m.name: m.tune_bounds for m in METHODS}
    base = load_run_config()
    for m in METHODS:
        bounds = tune.default_bounds(base.with_method(m.name))
        assert bounds == points.parse_bounds(m.tune_bounds, base.with_method(m.name))
        assert bounds


def test_the_labels_are_the_registry_s() -> None:
    from hyst_lab.analysis import compare, figures, report

    assert figures.METHOD_LABELS == {
        'command_filter': 'proposed (command filter)',
        'dsc': 'DSC baseline [20] (reconstruction)',
        'pid': 'PID baseline',
    } | {m.name: m.label for m in EXTERNAL_METHODS}
    assert figures.SHORT_LABELS == compare.LABELS == {m.name: m.short_label for m in METHODS}
    assert figures.METHODS == methods.PAPER_METHODS
    assert figures.OVERVIEW_METHODS == ('pid', *EXTRA_NAMES)
    assert figures.STYLES == {'command_filter': '-', 'dsc': '--'}
    assert (report.PROPOSED, report.BASELINE) == ('command_filter', 'dsc')


def _string_values(tree: ast.AST) -> list[ast.Constant]:
    """Return the string constants of ``tree`` that are values (no docstring, no bare text)."""
    text_only = {
        id(node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
    }
    return [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and id(node) not in text_only
    ]


def method_spellings(src: Path, *, in_text: bool = False) -> list[str]:
    """
    Return ``path:line: 'value'`` of each string constant under ``src`` that spells a name.

    A name's own module (:data:`OWNERS`) is left out for it. A constant spells a name when it
    is one (``in_text``: when it holds one as a word, as in ``'cf,dsc'`` or ``'(cf, dsc, pid)'``).
    """
    found = []
    for path in sorted(src.rglob('*.py')):
        tree = ast.parse(path.read_text(encoding='utf-8'), str(path))
        for node in sorted(_string_values(tree), key=lambda n: (n.lineno, n.col_offset)):
            value = node.value
            words = NAME_WORD.findall(value) if in_text else [value] if value in NAMES else []
            if any(OWNERS[w].resolve() != path.resolve() for w in words):
                found.append(f'{path.relative_to(src)}:{node.lineno}: {value!r}')
    return found


def test_no_module_but_the_registry_spells_a_method_name() -> None:
    assert len(list(SRC.rglob('*.py'))) > 100
    found = method_spellings(SRC)
    assert not found, "method names spelled outside their method's module:\n" + '\n'.join(found)


def test_no_message_or_help_text_spells_a_method_name() -> None:
    found = method_spellings(SRC, in_text=True)
    assert not found, 'texts naming a method outside its module:\n' + '\n'.join(found)


def test_the_spelling_check_sees_names_and_skips_docstrings(tmp_path: Path) -> None:
    module = tmp_path / 'mod.py'
    module.write_text(
        '"""Module docstring: command_filter, dsc, pid, cf."""\n'
        "A = 'dsc'\n"
        "B = {'cf': 1}\n"
        "C = f'{A}_plant.log'\n"
        "D = 'pid_kp'\n"
        "E = 'cf,dsc'\n"
        'def f() -> None:\n'
        '    """Docstring: pid."""\n'
        "    'bare text: pid'\n",
        encoding='utf-8',
    )
    assert method_spellings(tmp_path) == ["mod.py:2: 'dsc'", "mod.py:3: 'cf'"]
    assert method_spellings(tmp_path, in_text=True) == [
        "mod.py:2: 'dsc'",
        "mod.py:3: 'cf'",
        "mod.py:6: 'cf,dsc'",
    ]
