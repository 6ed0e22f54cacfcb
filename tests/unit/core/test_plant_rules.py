"""The plant node's plain rules: time and catch-up, peers, start, health, node checks."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from hyst_node_common.health import Counters, OK, WARN
from hyst_node_common.param_file import default_param_file, load_param_file, node_section
from hyst_node_common.paramspec import ConfigError
from hyst_sim.command_gate import CommandGate
from hyst_sim.config import PlantConfig
from hyst_sim.peer_watch import LockstepWatch, StartNeeds, StartWait, Waiting
from hyst_sim.plant_status import plant_statuses
from hyst_sim.sim_steps import CatchUp, SimSteps

MS = 1_000_000
TOPICS = ('/joint_states', '/clock', '/effort_controller/commands')


def paper() -> PlantConfig:
    return PlantConfig.from_params(
        node_section(load_param_file(Path(default_param_file())), '/plant')
    )


def test_steps_give_the_time_the_progress_line_and_the_end() -> None:
    steps = SimSteps(period_ns=MS, stop_after=2500, progress_ns=1000 * MS)
    lines = [k for k in range(1, 2501) if steps.advance()]
    assert lines == [1000, 2000], 'one progress line per simulated second'
    assert steps.done and steps.time_ns == 2_500_000_000 and steps.time_s == 2.5
    forever = SimSteps(period_ns=MS)
    assert not any(forever.advance() for _ in range(3000)) and not forever.done


def test_steps_of_the_paper_config() -> None:
    steps = SimSteps.of(paper())
    assert (steps.period_ns, steps.stop_after, steps.progress_ns) == (MS, 0, 0)


def test_catch_up_starts_at_the_first_command_and_counts_late_periods() -> None:
    c = CatchUp(period_ns=MS, max_catchup=50)
    assert not c.started
    with pytest.raises(RuntimeError, match='before start'):
        c.due(MS)
    c.start(5 * MS)  # the tick of deadline 5 ms found the first command: t = 0 at 4 ms
    assert c.origin_ns == 4 * MS and c.started
    assert c.due(5 * MS) == (1, 1) and c.late == 0
    c.steps += 1
    assert c.due(9 * MS) == (4, 4) and c.late == 3, 'woke 3 periods late'
    c.steps += 4
    assert c.due(209 * MS) == (200, 50) and c.late == 202, 'at most max_catchup at once'


def test_start_needs_per_mode() -> None:
    cfg = paper()
    lockstep = StartNeeds.of(replace(cfg, mode='lockstep', wait_for_subscribers=0))
    assert lockstep == StartNeeds(1, cfg.wait_for_clock_subscribers, 1)
    assert not lockstep.met(1, 0, 0) and lockstep.met(1, 0, 1)
    realtime = StartNeeds.of(replace(cfg, mode='realtime', wait_for_subscribers=0))
    assert realtime == StartNeeds(0, 0, 0) and realtime.met(0, 0, 0)


def test_start_wait_says_once_after_its_patience_what_is_missing() -> None:
    wait = StartWait(StartNeeds(2, 1, 1), patience_s=2.0, since_s=10.0)
    assert wait.report(11.9, (1, 0, 0), TOPICS) is None
    said = wait.report(12.0, (1, 0, 0), TOPICS)
    assert said == (
        'not started after 2.0 s, waiting for its peers: /joint_states has 1 of 2 '
        'subscriber(s) (wait_for_subscribers); /clock has 0 of 1 (wait_for_clock_subscribers); '
        '/effort_controller/commands has 0 of 1 publisher (a controller)'
    )
    assert wait.report(20.0, (1, 0, 0), TOPICS) is None, 'said once'
    realtime = StartWait(StartNeeds(1, 0, 0), patience_s=2.0, since_s=0.0)
    assert realtime.report(3.0, (0, 0, 0), TOPICS) == (
        'not started after 3.0 s, waiting for its peers: /joint_states has 0 of 1 '
        'subscriber(s) (wait_for_subscribers)'
    )


def test_lockstep_watch_republishes_after_a_peer_change_else_says_once() -> None:
    w = LockstepWatch(patience_s=2.0, counts=(1, 1))
    w.new_state(wall_ns=5, mono_s=100.0)
    assert w.observe(1, 1) is None and not w.changed
    assert w.action(101.9) is Waiting.NOTHING
    assert w.action(102.0) is Waiting.SAY and w.action(105.0) is Waiting.NOTHING
    assert w.observe(2, 1) == (1, 1) and w.changed
    assert w.action(105.0) is Waiting.REPUBLISH
    w.republish(105.0)
    assert w.republished == 1 and w.action(106.0) is Waiting.NOTHING, 'patience from the publish'
    w.new_state(wall_ns=7, mono_s=110.0)
    assert (w.sent_wall_ns, w.sent_mono_s, w.changed, w.said) == (7, 110.0, False, False)


class FakePlant:
    """What plant_statuses reads, with made-up counts."""

    def __init__(self, cfg: PlantConfig) -> None:
        self.config = cfg
        self.command_topic = '/effort_controller/commands'
        self.finished = False
        self.dt_s = 0.001
        self.timeline = SimSteps.of(cfg)
        self.catchup = CatchUp.of(cfg)
        self.gate = CommandGate.of(cfg)
        self.gate.watchdog_active = True
        self.commands_received = 0
        self.commands_applied = 0
        self.rejected_commands = 0
        self.held_command = 0.0
        self.watchdog_trips_after_start = 0
        self.started = False


def test_plant_statuses_warn_for_what_happened_since_the_last_report() -> None:
    plant = FakePlant(replace(paper(), mode='realtime'))
    health = Counters()
    sim, cmd = plant_statuses(plant, '/plant', health, None)
    assert sim.name == '/plant: simulation loop' and sim.hardware_id == 'joint1'
    assert (sim.level, sim.message) == (WARN, 'holding x(0) until the first valid command')
    assert cmd.level == OK, 'the watchdog before t = 0 is no finding'
    plant.started, plant.timeline.steps, plant.catchup.late, plant.rejected_commands = (
        True,
        10,
        3,
        2,
    )
    sim, cmd = plant_statuses(plant, '/plant', health, None)
    assert sim.message == '3 period(s) integrated late (caught up)'
    assert sim.values['steps_in_period'] == '10' and sim.values['rate_hz'] == '1000'
    assert cmd.message == 'watchdog: no valid command for 0.05 s, drive 0; 2 command(s) rejected'
    plant.gate.watchdog_active = False
    sim, cmd = plant_statuses(plant, '/plant', health, None)
    assert (sim.level, cmd.level) == (OK, OK), 'nothing new since the last report'


def test_node_checks_name_the_parameter() -> None:
    cfg = paper()
    cfg.check_node(use_sim_time=False)
    replace(cfg, mode='lockstep').check_node(use_sim_time=True)
    with pytest.raises(ConfigError, match=r"use_sim_time = True: .* /plant.mode = 'realtime'"):
        replace(cfg, mode='realtime').check_node(use_sim_time=True)
    motor = replace(cfg, model='arm_with_motor', initial_state=(0.5, 0.0, 0.0))
    with pytest.raises(ConfigError, match=r"/plant.model = 'arm_with_motor' has 3 states"):
        motor.check_node(use_sim_time=False)
