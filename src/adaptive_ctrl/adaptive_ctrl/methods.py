"""
The control methods: the one registry of their names, aliases, labels and parameters.

:data:`METHODS` lists them in the order every list of them follows: the paper's proposed
command-filter controller, its DSC baseline [20] and a PID baseline (:data:`BUILTIN_METHODS`,
the laws of :data:`BUILTIN_LAWS`), then those other packages add through the entry-point group
``hyst.methods`` (:data:`EXTERNAL_METHODS`, docs/extending.md; ``HYST_EXTERNAL_METHODS=0``
leaves them out). No ROS, no numpy.

A method is one module: its record ``METHOD = Method(...)`` and its law. An entry point
``NAME = MODULE:ATTR`` names the record ``ATTR`` of ``MODULE``. The registry reads every record
from the source without running the module (:func:`read_record`): the law modules import numba
and :mod:`adaptive_ctrl.laws`, which imports this registry, so importing them here would be slow
and circular. The record must therefore be a ``Method(...)`` call of literal values
(``law=__name__`` names the module itself; ``params`` is a tuple of ``param_spec(...)`` calls
of literal arguments).
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, MISSING, replace
import importlib.abc
from importlib.machinery import ModuleSpec, PathFinder
from importlib.metadata import entry_points, EntryPoint
import importlib.util
import os
import re
import sys

from hyst_node_common.paramspec import param_spec, ParamSpec, ParamValue

# The modules of the methods of this package, in registry order (each one's record: METHOD).
BUILTIN_LAWS = (
    'adaptive_ctrl.laws.command_filter',
    'adaptive_ctrl.laws.dsc',
    'adaptive_ctrl.laws.pid',
)


@dataclass(frozen=True)
class Method:
    """
    One control method and everything spelled per method.

    :param name: the value of the controller parameter ``method``, the key of its runs.
    :param law: the module of its law (:mod:`adaptive_ctrl.laws`).
    :param summary: its words in the description of the parameter ``method``.
    :param label: its name in tables, legends and reports.
    :param short_label: its name where space is short (figure statistics, comparisons).
    :param plain_label: its label without reference or caveat (a figure's missing-run notice).
    :param tune_bounds: the default search space of ``hyst tune`` (a ``--bounds`` spec).
    :param color: its matplotlib colour in the figures.
    :param aliases: the other names the CLI, the launch files and grid axes accept.
    :param proposed: the paper's proposed method (else a baseline).
    :param in_paper: compared in the paper's figures and claim (else: a run overview only).
    :param line_style: its line style in the paper's figures (None: not drawn there).
    :param params: the parameters of its law, declared here once: each a parameter of the
        controller node (``/controller``), for every method (a parameter file sets them all).
    :param defaults: their default values, for a method from another package (whose parameters
        ``config/paper.yaml`` does not list); a parameter file overrides them.
    :param stiff_rates: those of its parameters that are rates [1/s] of its states, which the
        forward-Euler step must resolve: ``control_period_s * rate <= 0.5``.
    :param stiff_time_constants: those that are time constants [s]: ``period / T <= 0.5``.
    """

    name: str
    law: str
    summary: str
    label: str
    short_label: str
    plain_label: str
    tune_bounds: str
    color: str
    aliases: tuple[str, ...] = ()
    proposed: bool = False
    in_paper: bool = False
    line_style: str | None = None
    params: tuple[ParamSpec, ...] = ()
    defaults: Mapping[str, ParamValue] = field(default_factory=dict, hash=False)
    stiff_rates: tuple[str, ...] = ()
    stiff_time_constants: tuple[str, ...] = ()

    @property
    def short_name(self) -> str:
        """Return the name the CLI shows: the first alias, else the name."""
        return self.aliases[0] if self.aliases else self.name

    @property
    def names(self) -> tuple[str, ...]:
        """Return every name that selects the method: its aliases, then its name."""
        return (*self.aliases, self.name)


ENTRY_POINT_GROUP = 'hyst.methods'
# The environment variable that leaves the entry points out when it is 0.
EXTERNAL_METHODS_ENV = 'HYST_EXTERNAL_METHODS'
# The names a law module defines (adaptive_ctrl.laws.check_law checks what they hold).
LAW_NAMES = ('FIELDS', 'Params', 'State', 'Diagnostics', 'make_params', 'initial_state', 'step')
# A method's name or alias: it goes into file names, comma-separated lists and parameters.
NAME_PATTERN = re.compile(r'[a-z][a-z0-9_]*')
_MODULE_PATTERN = re.compile(r'[A-Za-z_]\w*(\.[A-Za-z_]\w*)*')
_FIELD_NAMES = tuple(f.name for f in fields(Method))
_REQUIRED_FIELDS = tuple(
    f.name for f in fields(Method) if f.default is MISSING and f.default_factory is MISSING
)
# Its fields of type str (the annotations are strings here).
_STR_FIELDS = tuple(f.name for f in fields(Method) if f.type == 'str')


class MethodEntryPointError(RuntimeError):
    """An entry point of the group ``hyst.methods`` that does not give a usable method."""


def _problem(ep: EntryPoint, text: str) -> MethodEntryPointError:
    """Return the error naming ``ep`` (and its distribution) and what is wrong with it."""
    dist = getattr(ep, 'dist', None)
    of = f' of {dist.name} {dist.version}' if dist is not None else ''
    return MethodEntryPointError(
        f'{ENTRY_POINT_GROUP} entry point {ep.name!r} = {ep.value!r}{of}: {text}'
    )


def find_spec(module: str) -> ModuleSpec | None:
    """Return the spec of ``module`` without running it or its packages (None: not found)."""
    spec: ModuleSpec | None = None
    parts = module.split('.')
    for i in range(len(parts)):
        name = '.'.join(parts[: i + 1])
        loaded = sys.modules.get(name)
        try:
            if loaded is not None and loaded.__spec__ is not None:
                spec = loaded.__spec__
            elif spec is None:  # a top-level module: finding it runs nothing
                spec = importlib.util.find_spec(name)
            elif spec.submodule_search_locations is None:
                return None  # the parent is no package
            else:
                spec = PathFinder.find_spec(name, list(spec.submodule_search_locations))
        except (ImportError, ValueError):
            return None
        if spec is None:
            return None
    return spec


def module_source(spec: ModuleSpec) -> str | None:
    """Return the Python source of the module of ``spec`` (None: it has none, e.g. compiled)."""
    loader = spec.loader
    if spec.origin is None or not isinstance(loader, importlib.abc.InspectLoader):
        return None
    try:
        return loader.get_source(spec.name)
    except ImportError:
        return None


def _parse(ep: EntryPoint, module: str, what: str) -> ast.Module | None:
    """Return the syntax tree of ``module`` (None: no source); refuse it if absent or invalid."""
    spec = find_spec(module)
    if spec is None:
        raise _problem(ep, f'no {what} {module}')
    source = module_source(spec)
    if source is None:
        return None
    try:
        return ast.parse(source, spec.origin or module)
    except SyntaxError as exc:
        raise _problem(ep, f'{what} {module} does not parse: {exc}') from None


def _bound_names(body: Sequence[ast.stmt]) -> set[str] | None:
    """Return the names the top-level statements ``body`` bind (None: a ``*`` import)."""
    names: set[str] = set()
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                names.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            for alias in node.names:
                if alias.name == '*':
                    return None
                names.add(alias.asname or alias.name.split('.')[0])
        elif isinstance(node, (ast.If, ast.Try, ast.With)):  # e.g. try: import ... except
            blocks = [getattr(node, key, []) for key in ('body', 'orelse', 'finalbody')]
            blocks += [h.body for h in getattr(node, 'handlers', [])]
            for block in blocks:
                inner = _bound_names(block)
                if inner is None:
                    return None
                names |= inner
    return names


def _record_call(ep: EntryPoint, tree: ast.Module, module: str, attr: str) -> ast.Call:
    """Return the ``Method(...)`` call that ``attr`` of ``module`` is assigned (else refuse)."""
    found = [
        node.value
        for node in tree.body
        if isinstance(node, (ast.Assign, ast.AnnAssign))
        and node.value is not None
        and any(
            isinstance(t, ast.Name) and t.id == attr
            for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
        )
    ]
    if not found:
        raise _problem(ep, f'module {module} assigns no {attr} at its top level')
    if len(found) > 1:
        raise _problem(ep, f'module {module} assigns {attr} more than once')
    call = found[0]
    if isinstance(call, ast.Call) and (
        (isinstance(call.func, ast.Name) and call.func.id == 'Method')
        or (isinstance(call.func, ast.Attribute) and call.func.attr == 'Method')
    ):
        return call
    raise _problem(
        ep,
        f'{attr} = {ast.unparse(call)[:60]} is not a Method record: the registry reads '
        f'{attr} = Method(...) from the source, without running the module',
    )


def _literal(ep: EntryPoint, field: str, node: ast.expr, module: str) -> object:
    """Return the value of the literal ``node`` (``__name__``: ``module``), else refuse."""
    if isinstance(node, ast.Name) and node.id == '__name__':
        return module
    if field == 'params' and isinstance(node, (ast.Tuple, ast.List)):
        return tuple(_param_spec(ep, call, module) for call in node.elts)
    try:
        return ast.literal_eval(node)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        raise _problem(
            ep,
            f'Method field {field} = {ast.unparse(node)[:60]} is not a literal (the registry '
            'reads the record without running the module: strings, tuples, dicts, True/False, '
            'None; params a tuple of param_spec(...) calls)',
        ) from None


def _param_spec(ep: EntryPoint, node: ast.expr, module: str) -> ParamSpec:
    """Return the spec of the ``param_spec(...)`` call ``node`` of literal arguments."""
    func = node.func if isinstance(node, ast.Call) else None
    called = func.id if isinstance(func, ast.Name) else getattr(func, 'attr', None)
    if not isinstance(node, ast.Call) or called != 'param_spec':
        raise _problem(ep, f'params entry {ast.unparse(node)[:60]} is not a param_spec(...) call')
    args = [_literal(ep, 'param_spec', a, module) for a in node.args]
    kwargs = {kw.arg or '**': _literal(ep, 'param_spec', kw.value, module) for kw in node.keywords}
    try:
        spec = param_spec(*args, **kwargs)  # type: ignore[arg-type]  # param_spec checks
    except (TypeError, ValueError) as exc:
        raise _problem(ep, f'params entry {ast.unparse(node)[:60]}: {exc}') from None
    if not isinstance(spec.name, str) or not NAME_PATTERN.fullmatch(spec.name):
        raise _problem(ep, f'parameter names must match {NAME_PATTERN.pattern}: {spec.name!r}')
    return spec


def _check_values(ep: EntryPoint, values: dict[str, object], builtin: bool) -> Method:
    """Return the Method of the field ``values`` if each has its type, else refuse."""
    missing = [f for f in _REQUIRED_FIELDS if f not in values]
    if missing:
        raise _problem(ep, f'the Method record lacks {", ".join(missing)}')
    wrong = [f for f in _STR_FIELDS if not isinstance(values[f], str)]
    for name in ('aliases', 'stiff_rates', 'stiff_time_constants'):
        value = values.get(name, ())
        if not (isinstance(value, tuple) and all(isinstance(a, str) for a in value)):
            wrong.append(f'{name} (a tuple of strings)')
    wrong += [f for f in ('proposed', 'in_paper') if not isinstance(values.get(f, False), bool)]
    if not (values.get('line_style') is None or isinstance(values['line_style'], str)):
        wrong.append('line_style (a string or None)')
    if not isinstance(values.get('defaults', {}), dict):
        wrong.append('defaults (a dict)')
    if wrong:
        raise _problem(ep, f'Method fields of the wrong type: {", ".join(wrong)}')
    m = Method(**values)  # type: ignore[arg-type]  # the types are checked above
    bad = [n for n in m.names if not NAME_PATTERN.fullmatch(n)]
    if bad:
        raise _problem(ep, f'method names must match {NAME_PATTERN.pattern}, got {bad}')
    if len(set(m.names)) != len(m.names):
        raise _problem(ep, f'its name and aliases {m.names} repeat a name')
    if not _MODULE_PATTERN.fullmatch(m.law):
        raise _problem(ep, f'law {m.law!r} is not a module name')
    m = replace(m, defaults=_checked_defaults(ep, m, builtin))
    if builtin:
        return m
    if m.proposed or m.in_paper:
        raise _problem(
            ep,
            'proposed and in_paper must be False: the paper compares its proposed method '
            'with its baseline, an added method is shown outside that comparison',
        )
    if ep.name != m.name:
        raise _problem(ep, f'the entry point must be named after its method {m.name!r}')
    return m


def _checked_defaults(ep: EntryPoint, m: Method, builtin: bool) -> dict[str, ParamValue]:
    """
    Return the defaults of ``m``'s parameters, checked; refuse a repeated name or a bad default.

    A method from another package names its parameters after itself (``NAME_...`` for its
    name or an alias), so that they cannot clash with the project's, and gives each a
    default; the built-in methods' defaults are in ``config/paper.yaml``.
    """
    names = [spec.name for spec in m.params]
    if len(set(names)) != len(names):
        raise _problem(ep, f'its parameters {names} repeat a name')
    stiff = [n for n in (*m.stiff_rates, *m.stiff_time_constants) if n not in names]
    if stiff:
        raise _problem(ep, f'stiff_rates or stiff_time_constants name no parameter: {stiff}')
    if builtin:
        if m.defaults:
            raise _problem(ep, 'the defaults of a built-in method are in config/paper.yaml')
        return {}
    prefixes = tuple(f'{n}_' for n in m.names)
    foreign = [n for n in names if not n.startswith(prefixes)]
    if foreign:
        raise _problem(ep, f'parameter {foreign[0]} must begin with {" or ".join(prefixes)}')
    undeclared = sorted(set(m.defaults) - set(names))
    if undeclared:
        raise _problem(ep, f'defaults given for no parameter of it: {undeclared}')
    missing = [spec.name for spec in m.params if spec.name not in m.defaults]
    if missing:
        raise _problem(ep, f'parameter {missing[0]} has no default (Method defaults)')
    try:
        return {spec.name: spec.check(m.defaults[spec.name], '') for spec in m.params}
    except ValueError as exc:
        raise _problem(ep, f'the default of {exc}') from None


def read_record(ep: EntryPoint) -> Method:
    """
    Return the Method record that ``ep`` names, read from its module's source (not run).

    :raises MethodEntryPointError: naming ``ep``.
    """
    return _read(ep)[0]


def _read(ep: EntryPoint, builtin: bool = False) -> tuple[Method, str, ast.Module]:
    """Return the record of ``ep`` (:func:`read_record`), its module and the module's tree."""
    match = EntryPoint.pattern.match(ep.value)
    module, attr = (match.group('module'), match.group('attr')) if match else ('', None)
    if not module or attr is None or not attr.isidentifier():
        raise _problem(ep, 'expected MODULE:ATTR, ATTR the name of its Method record')
    tree = _parse(ep, module, 'module')
    if tree is None:
        raise _problem(ep, f'module {module} has no Python source to read its record from')
    call = _record_call(ep, tree, module, attr)
    if len(call.args) > len(_FIELD_NAMES) or any(isinstance(a, ast.Starred) for a in call.args):
        raise _problem(ep, f'Method takes {len(_FIELD_NAMES)} fields ({", ".join(_FIELD_NAMES)})')
    values = {f: _literal(ep, f, a, module) for f, a in zip(_FIELD_NAMES, call.args)}
    for kw in call.keywords:
        if kw.arg is None or kw.arg not in _FIELD_NAMES:
            what = '**' if kw.arg is None else kw.arg
            raise _problem(ep, f'Method has no field {what!r}: {", ".join(_FIELD_NAMES)}')
        if kw.arg in values:
            raise _problem(ep, f'Method field {kw.arg} is given twice')
        values[kw.arg] = _literal(ep, kw.arg, kw.value, module)
    return _check_values(ep, values, builtin), module, tree


def _check_law_names(ep: EntryPoint, m: Method, module: str, tree: ast.Module) -> None:
    """Refuse a law module that cannot be found or binds no name the law contract needs."""
    if m.law != module:
        law_tree = _parse(ep, m.law, 'law module')
        if law_tree is None:  # compiled: adaptive_ctrl.laws.check_law checks it when loaded
            return
        tree = law_tree
    bound = _bound_names(tree.body)
    missing = [] if bound is None else [n for n in LAW_NAMES if n not in bound]
    if missing:
        raise _problem(
            ep,
            f'law module {m.law} is not a law: it defines no {", ".join(missing)} '
            '(the law contract: adaptive_ctrl.laws)',
        )


def external_methods(eps: Iterable[EntryPoint], taken: Sequence[Method]) -> tuple[Method, ...]:
    """
    Return the methods the entry points ``eps`` name, in the order of their names.

    :raises MethodEntryPointError: naming the entry point, if its record is not valid
        (:func:`read_record`), a name, alias or law module of it is that of a method of
        ``taken`` or of an entry point before it, or its law module cannot be found or lacks a
        name of the law contract (``adaptive_ctrl.laws.check_law`` checks the law when loaded).
    """
    found: list[Method] = []
    for ep in sorted(eps, key=lambda e: (e.name, e.value)):
        m, module, tree = _read(ep)
        others = (*taken, *found)
        for name in m.names:
            owner = next((o for o in others if name in o.names), None)
            if owner is not None:
                raise _problem(ep, f'the name {name!r} is taken by the method {owner.name!r}')
        owner = next((o for o in others if o.law == m.law), None)
        if owner is not None:
            raise _problem(ep, f'the law module {m.law} is that of the method {owner.name!r}')
        for spec in m.params:
            owner = next((o for o in others if spec.name in {q.name for q in o.params}), None)
            if owner is not None:
                raise _problem(ep, f'parameter {spec.name} is that of the method {owner.name!r}')
        _check_law_names(ep, m, module, tree)
        found.append(m)
    return tuple(found)


def _installed_methods() -> tuple[Method, ...]:
    """Return the methods of the installed ``hyst.methods`` entry points (none if disabled)."""
    if os.environ.get(EXTERNAL_METHODS_ENV, '').strip() == '0':
        return ()
    try:
        return external_methods(entry_points(group=ENTRY_POINT_GROUP), BUILTIN_METHODS)
    except MethodEntryPointError as exc:
        raise MethodEntryPointError(
            f'{exc} (fix or uninstall its package; {EXTERNAL_METHODS_ENV}=0 leaves every '
            f'{ENTRY_POINT_GROUP} entry point out)'
        ) from None


def _builtin_methods() -> tuple[Method, ...]:
    """Return the records of :data:`BUILTIN_LAWS`, read as an entry point's are."""
    found = []
    for law in BUILTIN_LAWS:
        ep = EntryPoint(law.rsplit('.', 1)[1], f'{law}:METHOD', ENTRY_POINT_GROUP)
        found.append(_read(ep, builtin=True)[0])
    return tuple(found)


BUILTIN_METHODS: tuple[Method, ...] = _builtin_methods()
# The methods other packages add (docs/extending.md), after the built-in ones.
EXTERNAL_METHODS: tuple[Method, ...] = _installed_methods()
METHODS: tuple[Method, ...] = BUILTIN_METHODS + EXTERNAL_METHODS
BY_NAME: dict[str, Method] = {m.name: m for m in METHODS}
_BY_ANY_NAME: dict[str, Method] = {n: m for m in METHODS for n in m.names}
# The methods of the paper's comparison, the proposed one first.
PAPER_METHODS: tuple[str, ...] = tuple(m.name for m in METHODS if m.in_paper)
PROPOSED: str = next(m.name for m in METHODS if m.proposed)
BASELINE: str = next(m.name for m in METHODS if m.in_paper and not m.proposed)
COMMAND_FILTER, DSC, PID = (m.name for m in BUILTIN_METHODS)

if len(_BY_ANY_NAME) != sum(len(m.names) for m in METHODS):
    raise AssertionError('a method name or alias is given twice')
if len({m.law for m in METHODS}) != len(METHODS):
    raise AssertionError('two methods share a law module')
if [m.name for m in METHODS if m.proposed] != [PROPOSED] or PAPER_METHODS != (PROPOSED, BASELINE):
    raise AssertionError('the paper compares one proposed method with one baseline, in order')


def method(name_or_alias: str) -> Method:
    """
    Return the method of a name or an alias.

    :raises ValueError: naming the unknown name and the accepted ones.
    """
    try:
        return _BY_ANY_NAME[name_or_alias]
    except KeyError:
        accepted = ', '.join(_BY_ANY_NAME)
        raise ValueError(f'unknown method {name_or_alias!r} (accepted: {accepted})') from None


def method_names() -> tuple[str, ...]:
    """Return the names of the methods in registry order."""
    return tuple(m.name for m in METHODS)


def short_names() -> tuple[str, ...]:
    """Return the names the CLI shows (:attr:`Method.short_name`) in registry order."""
    return tuple(m.short_name for m in METHODS)


def aliases() -> dict[str, str]:
    """Return every accepted name (per method its aliases, then its name) -> the method's name."""
    return {n: m.name for n, m in _BY_ANY_NAME.items()}


def word_list(words: Iterable[str], conjunction: str = 'or') -> str:
    """Return ``words`` as prose: ``a``, ``a or b``, ``a, b or c`` (or another conjunction)."""
    items = list(words)
    if len(items) < 2:
        return ''.join(items)
    return ', '.join(items[:-1]) + f' {conjunction} ' + items[-1]
