"""CommandGate and periods_due: the plant's real-time command rules without ROS."""

from __future__ import annotations

from hyst_sim.command_gate import CommandGate, periods_due

MS = 1_000_000
A, B = b'a' * 16, b'b' * 16
NAMES = {A: '/controller', B: '/controller2'}


def gate(wanted: str = '') -> CommandGate:
    return CommandGate(timeout_ns=50 * MS, release_ns=500 * MS, wanted=wanted)


def test_the_first_publisher_commands_and_the_others_are_foreign() -> None:
    g = gate()
    assert g.admit(A, 0, NAMES) and g.commander_name == '/controller'
    assert not g.admit(B, 0, NAMES) and g.foreign == 1 and B in g.foreign_gids
    assert g.admit(A, 0, NAMES)


def test_a_named_commander_waits_for_its_name() -> None:
    g = gate('/controller2')
    assert not g.admit(B, 0, {}), 'not chosen while its name is unknown'
    assert g.foreign == 0, 'and not counted as foreign either'
    assert not g.admit(A, 0, NAMES) and g.foreign == 1
    assert g.admit(B, 0, NAMES) and g.commander_gid == B


def test_watchdog_trips_once_and_a_command_releases_it() -> None:
    g = gate()
    assert g.tick(0, 0).timed_out, 'no command yet: zero'
    g.admit(A, 0, NAMES)
    assert g.accepted(10 * MS) is True  # ends the watchdog of the start
    assert not g.tick(40 * MS, 0).timed_out
    first = g.tick(61 * MS, 0)
    assert first.timed_out and first.tripped and g.trips == 2
    again = g.tick(70 * MS, 0)
    assert again.timed_out and not again.tripped, 'said once per trip'
    assert g.accepted(80 * MS) is True and not g.watchdog_active


def test_a_silent_commander_is_released_late_and_its_old_commands_are_stale() -> None:
    g = gate()
    g.admit(A, 0, NAMES)
    g.accepted(0)
    assert g.tick(100 * MS, 5_000).released is None, 'the watchdog trips, the commander stays'
    assert not g.admit(B, 6_000, NAMES), 'another publisher is still foreign'
    released = g.tick(501 * MS, 7_000)
    assert released.released == '/controller' and g.commander_gid is None
    assert not g.admit(A, 6_999, NAMES) and g.stale == 1, 'published before the release'
    assert g.admit(B, 7_001, NAMES) and g.commander_name == '/controller2'


def test_periods_due_catch_up_in_bounded_steps() -> None:
    assert periods_due(1 * MS, 0, MS, 0, 50) == (1, 1)
    assert periods_due(6 * MS, 0, MS, 1, 50) == (5, 5)
    assert periods_due(206 * MS, 0, MS, 6, 50) == (200, 50)
    assert periods_due(6 * MS + 10, 0, MS, 6, 50) == (0, 0)
