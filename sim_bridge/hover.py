"""The quickest real thing the project does: the drone holding station in crosswind.

Runs the full physics core (Von Kármán wind, coaxial propulsion, structural drag, 6-DOF
body, ArduPilot-like LLFC in HOLD) for one trajectory and summarises what a flight-test
engineer would look at first.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from sim_bridge.physics.llfc import LLFCMode
from sim_bridge.physics.quat import euler_from_quat_batch
from sim_bridge.physics.vehicle import Simulator
from sim_bridge.physics.wind import WindParams


@dataclass(frozen=True)
class HoverSummary:
    """Figures of one simulated hover."""

    wind_kmh: float
    sigma_kmh: float
    duration_s: float
    max_horizontal_error_m: float
    rms_horizontal_error_m: float
    max_altitude_error_m: float
    max_lean_deg: float
    mean_lean_deg: float
    mean_wind_measured_kmh: float
    wall_s: float
    diverged: bool

    @property
    def ok(self) -> bool:
        """The simulation stayed finite."""
        return not self.diverged

    def render(self) -> str:
        """Human-readable report."""
        rt = self.duration_s / self.wall_s if self.wall_s > 0 else math.inf
        return "\n".join([
            f"linelander hover: {self.duration_s:.0f} s in {self.wind_kmh:.1f} km/h mean "
            f"crosswind, sigma {self.sigma_kmh:.1f} km/h (Von Karman)",
            f"  wind at the drone (measured mean) : {self.mean_wind_measured_kmh:6.1f} km/h",
            f"  horizontal position error max/rms : {self.max_horizontal_error_m:6.2f} / "
            f"{self.rms_horizontal_error_m:.2f} m",
            f"  altitude error max                : {self.max_altitude_error_m:6.2f} m",
            f"  lean angle max/mean               : {self.max_lean_deg:6.1f} / "
            f"{self.mean_lean_deg:.1f} deg",
            f"  wall time                         : {self.wall_s:6.2f} s "
            f"({rt:.0f}x real time)",
            "  result                            : " + ("OK" if self.ok else "DIVERGED"),
        ])


def run_hover(*, wind_kmh: float = 20.0, sigma_kmh: float = 3.6, from_deg: float = 90.0,
              duration_s: float = 30.0, seed: int = 1, altitude_m: float = 20.0
              ) -> HoverSummary:
    """Hold position at ``altitude_m`` for ``duration_s`` in the given wind."""
    wind = WindParams(mean_speed_m_s=wind_kmh / 3.6, from_deg=from_deg,
                      sigma_m_s=sigma_kmh / 3.6, altitude_m=altitude_m)
    sim = Simulator(n=1, seed=seed, wind=wind)
    # 8 m to the side of the default world's conductor (NED origin, 20 m up), upwind of it
    # for the default wind, so the hold never touches the line.
    start = np.array([[0.0, 8.0, -altitude_m]])
    sim.reset(start, 0.0)
    sim.set_inputs(mode=LLFCMode.HOLD)
    steps_per_chunk = 40
    n_chunks = max(1, round(duration_s / (steps_per_chunk * sim.params.dt_s)))
    err_h, err_z, lean, wind_h = [], [], [], []
    t0 = time.perf_counter()
    for _ in range(n_chunks):
        st = sim.advance(steps_per_chunk)
        d = st.pos_ned_m[0] - start[0]
        err_h.append(math.hypot(d[0], d[1]))
        err_z.append(abs(d[2]))
        rpy = euler_from_quat_batch(st.q_ned_frd)[0]
        lean.append(math.degrees(math.acos(min(1.0, math.cos(rpy[0]) * math.cos(rpy[1])))))
        wind_h.append(math.hypot(st.wind_ned_m_s[0, 0], st.wind_ned_m_s[0, 1]))
    wall = time.perf_counter() - t0
    settle = len(err_h) // 5  # ignore the first fifth: the wind ramps the vehicle into trim
    eh = np.array(err_h[settle:])
    return HoverSummary(
        wind_kmh=wind_kmh, sigma_kmh=sigma_kmh, duration_s=n_chunks * steps_per_chunk
        * sim.params.dt_s,
        max_horizontal_error_m=float(eh.max()), rms_horizontal_error_m=float(
            np.sqrt(np.mean(eh**2))),
        max_altitude_error_m=float(max(err_z[settle:])), max_lean_deg=float(max(lean)),
        mean_lean_deg=float(np.mean(lean[settle:])),
        mean_wind_measured_kmh=float(np.mean(wind_h) * 3.6), wall_s=wall,
        diverged=bool(sim.state.diverged[0]),
    )
