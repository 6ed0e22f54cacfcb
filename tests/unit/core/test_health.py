"""Health statuses by diagnostic_updater's conventions: levels, messages, deltas."""

from __future__ import annotations

from hyst_node_common.health import Counters, ERROR, OK, Status, WARN


def test_a_status_reports_its_worst_finding_first() -> None:
    s = Status('/arm1/controller: control loop', 'joint1')
    assert (s.level, s.message) == (OK, 'OK')
    s.warn('3 step(s) saturated')
    s.error('control stopped')
    s.warn('1 reset')
    assert s.level == ERROR
    assert s.message == 'control stopped; 3 step(s) saturated; 1 reset'
    s.add('rate_hz', 1000.0)
    s.add('control_stopped', True)
    s.add('steps', 12)
    assert s.values == {'rate_hz': '1000', 'control_stopped': 'true', 'steps': '12'}


def test_counters_give_what_happened_since_the_last_report() -> None:
    c = Counters()
    assert c.delta({'rejected': 2, 'late': 0}) == {'rejected': 2, 'late': 0}
    assert c.delta({'rejected': 2, 'late': 5}) == {'rejected': 0, 'late': 5}
    assert c.delta({'rejected': 3, 'late': 5}) == {'rejected': 1, 'late': 0}


def test_warn_keeps_a_higher_level() -> None:
    s = Status('n: t', 'j')
    s.error('e')
    s.warn('w')
    assert s.level == ERROR and s.message == 'e; w'
    assert WARN < ERROR


def test_warn_counts_warns_for_the_counts_that_moved_in_order() -> None:
    s = Status('n: t', 'j')
    s.warn_counts(
        {'late': 0, 'rejected': 2, 'foreign': 1},
        {'foreign': '{n} foreign', 'late': '{n} late', 'rejected': '{n} rejected'},
    )
    assert s.level == WARN and s.message == '1 foreign; 2 rejected'
    quiet = Status('n: t', 'j')
    quiet.warn_counts({'late': 0}, {'late': '{n} late'})
    assert (quiet.level, quiet.message) == (OK, 'OK')
