"""
Benchmarks behind the timing numbers quoted in the README (not run by the tests).

Run: ``source scripts/env.sh && python benchmarks/bench.py [--repeat 3]``. Prints JSON with
the median wall time of a 20 s offline run per method and the lockstep step rate of plant and
controller in one rclpy executor (DDS on loopback, a ROS domain of its own).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

from hyst_lab.params import load_run_config
from hyst_lab.ros_run import ros_environment
from hyst_lab.simulate import simulate

LOCKSTEP_STEPS = 3000


def bench_offline(repeat: int) -> dict[str, float]:
    """Return the median wall time [s] of the 20 s paper example per method."""
    cfg = load_run_config()
    out = {}
    for method in ('command_filter', 'dsc'):
        times = []
        for _ in range(repeat):
            start = time.perf_counter()
            simulate(cfg.with_method(method))
            times.append(time.perf_counter() - start)
        out[method] = statistics.median(times)
    return out


def bench_lockstep(repeat: int) -> float:
    """Return the median lockstep step rate [steps/s] of both nodes in one executor."""
    os.environ.update(ros_environment())
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from adaptive_ctrl.controller_node import ControllerNode
    from hyst_sim.plant_node import PlantNode

    rates = []
    for _ in range(repeat):
        ctx = Context()
        rclpy.init(context=ctx)
        plant = PlantNode(context=ctx)
        ctrl = ControllerNode(
            context=ctx, parameter_overrides=[Parameter('use_sim_time', value=True)]
        )
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(plant)
        executor.add_node(ctrl)
        try:
            while plant.step_index == 0:
                executor.spin_once(timeout_sec=0.1)
            start, first = time.perf_counter(), plant.step_index
            while plant.step_index < first + LOCKSTEP_STEPS:
                executor.spin_once(timeout_sec=0.1)
            rates.append(LOCKSTEP_STEPS / (time.perf_counter() - start))
        finally:
            executor.shutdown()
            plant.destroy_node()
            ctrl.destroy_node()
            rclpy.try_shutdown(context=ctx)
    return statistics.median(rates)


def main() -> None:
    """Run the benchmarks and print JSON."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--repeat', type=int, default=3)
    args = parser.parse_args()
    result = {
        'offline_20s_run_wall_s': bench_offline(args.repeat),
        'lockstep_inprocess_steps_per_s': bench_lockstep(args.repeat),
        'cpu_count': os.cpu_count(),
    }
    print(json.dumps(result, indent=2))


if __name__ == '__main__':
    main()
