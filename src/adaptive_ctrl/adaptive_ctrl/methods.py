"""
The control methods: the one registry of their names, aliases, labels and defaults.

:data:`METHODS` lists the methods in the order every list of them follows (the parameter's
choices, the CLI's and the launch files' names, table columns): the paper's proposed
command-filter controller, the DSC baseline [20] it is compared with, and a PID baseline the
paper does not have. A method's names, labels, law module and defaults are fields of its
:class:`Method` (its law, parameters, state and diagnostic fields are its law module's, see
:mod:`adaptive_ctrl.laws`); other modules import the name constants (:data:`COMMAND_FILTER`,
:data:`DSC`, :data:`PID`) or look a method up with :func:`method` instead of spelling its
name. No ROS, no numpy.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

COMMAND_FILTER = 'command_filter'
DSC = 'dsc'
PID = 'pid'

# The default `hyst tune` search space of the adaptive methods: the design constants the paper
# chose by trial and error, k_i, a_i (every element in the range), rho and beta.
_ADAPTIVE_BOUNDS = 'gains_k=2:40,gains_a=0.1:10,adaptation_rho=0.05:5,adaptation_beta=0.1:20'


@dataclass(frozen=True)
class Method:
    """
    One control method and everything spelled per method.

    :param name: the value of the controller parameter ``method``, the key of its runs.
    :param law: the module of its law (:mod:`adaptive_ctrl.laws`).
    :param aliases: the other names the CLI, the launch files and grid axes accept.
    :param summary: its words in the description of the parameter ``method``.
    :param label: its name in tables, legends and reports.
    :param short_label: its name where space is short (figure statistics, comparisons).
    :param plain_label: its label without reference or caveat (a figure's missing-run notice).
    :param proposed: the paper's proposed method (else a baseline).
    :param in_paper: compared in the paper's figures and claim (else: a run overview only).
    :param tune_bounds: the default search space of ``hyst tune`` (a ``--bounds`` spec).
    :param color: its matplotlib colour in the figures.
    :param line_style: its line style in the paper's figures (None: not drawn there).
    """

    name: str
    law: str
    aliases: tuple[str, ...]
    summary: str
    label: str
    short_label: str
    plain_label: str
    proposed: bool
    in_paper: bool
    tune_bounds: str
    color: str
    line_style: str | None

    @property
    def short_name(self) -> str:
        """Return the name the CLI shows: the first alias, else the name."""
        return self.aliases[0] if self.aliases else self.name

    @property
    def names(self) -> tuple[str, ...]:
        """Return every name that selects the method: its aliases, then its name."""
        return (*self.aliases, self.name)


METHODS: tuple[Method, ...] = (
    Method(
        name=COMMAND_FILTER,
        law='adaptive_ctrl.laws.command_filter',
        aliases=('cf',),
        summary='the paper',
        label='proposed (command filter)',
        short_label='proposed',
        plain_label='proposed (command filter)',
        proposed=True,
        in_paper=True,
        tune_bounds=_ADAPTIVE_BOUNDS,
        color='tab:blue',
        line_style='-',
    ),
    Method(
        name=DSC,
        law='adaptive_ctrl.laws.dsc',
        aliases=(),
        summary='baseline [20], a reconstruction',
        label='DSC baseline [20] (reconstruction)',
        short_label='DSC [20]',
        plain_label='DSC baseline',
        proposed=False,
        in_paper=True,
        tune_bounds=_ADAPTIVE_BOUNDS,
        color='tab:red',
        line_style='--',
    ),
    Method(
        name=PID,
        law='adaptive_ctrl.laws.pid',
        aliases=(),
        summary='baseline: PID on e_1 with conditional-integration anti-windup',
        label='PID baseline',
        short_label='PID',
        plain_label='PID baseline',
        proposed=False,
        in_paper=False,
        # Its three gains, from 0 (term off) to 25-125 times the hand-chosen ones.
        tune_bounds='pid_kp=0:500,pid_ki=0:5000,pid_kd=0:100',
        color='tab:green',
        line_style=None,
    ),
)
BY_NAME: dict[str, Method] = {m.name: m for m in METHODS}
_BY_ANY_NAME: dict[str, Method] = {n: m for m in METHODS for n in m.names}
# The methods of the paper's comparison, the proposed one first.
PAPER_METHODS: tuple[str, ...] = tuple(m.name for m in METHODS if m.in_paper)
PROPOSED: str = next(m.name for m in METHODS if m.proposed)
BASELINE: str = next(m.name for m in METHODS if m.in_paper and not m.proposed)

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
