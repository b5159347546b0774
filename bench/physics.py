"""Physics-core throughput: trajectory-steps per second at N = 1, 10³, 10⁴, 10⁵.

One "trajectory-step" is one 400 Hz physics step of one trajectory: LLFC cascade + mixer,
wind filter, 8 motors, 4 coaxial pairs, drag, contact, RK4 rigid body. The vehicles hover
in HOLD 2 m above the conductor (where a landing starts; until 2026-12-13 the bench hovered
them at the conductor's height, inside it, which also timed contact forces every step)
in 20 km/h Von Kármán crosswind (wind noise drawn per trajectory, included in the
timing). Prints a table and ends with one JSON line.

Usage: python bench/physics.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numba
import numpy as np

from sim_bridge.physics.llfc import LLFCMode
from sim_bridge.physics.vehicle import Simulator, advance
from sim_bridge.physics.wind import WindParams, draw_wind_noise


def _rate(n: int, n_steps: int, repeats: int) -> tuple[float, float]:
    sim = Simulator(n=n, seed=7, wind=WindParams(mean_speed_m_s=20 / 3.6))
    sim.reset(np.tile([0.0, 0.0, -22.0], (n, 1)), 0.0)
    sim.set_inputs(mode=LLFCMode.HOLD)
    sim.advance(n_steps)  # warm-up: compile / page in
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.advance(n_steps)
        best = min(best, time.perf_counter() - t0)
    return best, n * n_steps / best


def _step_us_n1(calls: int) -> float:
    """Wall time of one single-step advance at N = 1 (what the fake FCU pays per tick)."""
    sim = Simulator(n=1, seed=7, wind=WindParams(mean_speed_m_s=20 / 3.6))
    sim.reset(np.array([[0.0, 0.0, -22.0]]), 0.0)
    sim.set_inputs(mode=LLFCMode.HOLD)
    noise = draw_wind_noise(sim.rngs, 1)
    state = sim.state
    for _ in range(100):
        state = advance(sim.params, sim.wind, state, sim.inputs, noise, 1, inplace=True)
    t0 = time.perf_counter()
    for _ in range(calls):
        state = advance(sim.params, sim.wind, state, sim.inputs, noise, 1, inplace=True)
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> None:
    """Run the benchmark and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer steps (smoke run)")
    args = ap.parse_args()
    q = args.quick
    print(f"numba {numba.__version__}, threads {numba.get_num_threads()}")
    step_us = _step_us_n1(500 if q else 5000)
    print(f"N = 1      : one step (advance(n_steps=1)) {step_us:8.1f} us")
    figures: dict[str, float] = {"step_us_n1": round(step_us, 2)}
    for n, steps, key in ((1, 4000, None), (1000, 400, "steps_per_s_n1e3"),
                          (10_000, 100, "steps_per_s_n1e4"), (100_000, 20, "steps_per_s_n1e5")):
        if q:
            steps = max(4, steps // 10)
        wall, rate = _rate(n, steps, 1 if n >= 100_000 else 3)
        print(f"N = {n:<7d}: {steps:5d} steps in {wall:7.3f} s -> {rate:12.0f} trajectory-steps/s")
        if key:
            figures[key] = round(rate)
        else:
            figures["steps_per_s_n1"] = round(rate)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    figures["peak_rss_mb"] = round(peak, 1)
    print(f"peak RSS {peak:.0f} MB")
    print(json.dumps({"bench": "physics", "figures": figures}))


if __name__ == "__main__":
    main()
