"""``linelander replay RECORD``: plot a flight record (matplotlib, Agg backend, PNG).

Three panels: the drone's path in the cable frame (lateral offset y against height h
above the conductor, coloured by phase, with the TSLS target zone, the ready-to-align
zone and the legs zone drawn), the errors over time (y, h − target height, yaw error),
and the velocity setpoints over time, with the phases shaded and the outcome in the title.
matplotlib is an optional dependency (``pip install 'linelander[replay]'``); the flight
code never imports this module.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from companion.errors import RecordError
from companion.records import load_record

__all__ = ["plot_record"]

_PHASE_COLOURS = {"IDLE": "#999999", "APPROACH": "#1f77b4", "ALIGN": "#1f77b4",
                  "GATE": "#2ca02c", "DESCEND": "#ff7f0e", "TOUCHDOWN": "#9467bd",
                  "LANDED": "#8c564b", "ABORT": "#d62728", "CLIMB_OUT": "#d62728",
                  "HANDBACK": "#7f7f7f"}


def _num(v: Any) -> float:
    return float(v) if isinstance(v, int | float) else math.nan


def plot_record(record: Path, out: Path | None = None, *,
                gate: dict[str, float] | None = None) -> Path:
    """Plot ``record`` (a record folder or its decisions.jsonl) to a PNG; returns its path."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Rectangle
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise RecordError("matplotlib is needed: pip install 'linelander[replay]'") from exc
    ticks, decisions, result = load_record(record)
    if not ticks:
        raise RecordError(f"{record}: no control ticks recorded")
    folder = record if record.is_dir() else record.parent
    out = out or folder / "replay.png"
    t0 = _num(ticks[0].get("t_s"))
    t = [_num(k.get("t_s")) - t0 for k in ticks]
    y = [_num(k.get("y_m")) for k in ticks]
    h = [_num(k.get("h_m")) for k in ticks]
    yaw = [_num(k.get("yaw_err_rad")) for k in ticks]
    phases = [str(k.get("phase", "?")) for k in ticks]
    sp = [k.get("sp_body_m_s") or [math.nan] * 3 for k in ticks]
    g = gate or {"zone_y_min_m": -0.15, "zone_y_max_m": 0.15, "zone_h_min_m": 1.05,
                 "zone_h_max_m": 1.35, "target_h_m": 1.2}

    fig = Figure(figsize=(11, 9), dpi=100)
    FigureCanvasAgg(fig)
    ax_path = fig.add_subplot(2, 2, (1, 3))
    ax_err = fig.add_subplot(2, 2, 2)
    ax_sp = fig.add_subplot(2, 2, 4, sharex=ax_err)

    for ph in dict.fromkeys(phases):
        idx = [i for i, p in enumerate(phases) if p == ph]
        ax_path.plot([y[i] for i in idx], [h[i] for i in idx], ".", ms=2,
                     color=_PHASE_COLOURS.get(ph, "k"), label=ph)
    ax_path.add_patch(Rectangle((g["zone_y_min_m"], g["zone_h_min_m"]),
                                g["zone_y_max_m"] - g["zone_y_min_m"],
                                g["zone_h_max_m"] - g["zone_h_min_m"], fill=False, ec="g",
                                lw=1.5, label="TSLS target zone"))
    ax_path.add_patch(Rectangle((-1.5, 1.5), 3.0, 1.0, fill=False, ec="0.5", ls="--",
                                label="ready-to-align zone"))
    ax_path.add_patch(Rectangle((-0.2, 0.2), 0.4, 0.35, fill=False, ec="#9467bd", ls=":",
                                label="legs zone (seated h 0.2-0.55)"))
    ax_path.plot([0], [0], "ko", ms=8, label="conductor")
    ax_path.set_xlabel("y, lateral offset from the conductor (m)")
    ax_path.set_ylabel("h, height above the conductor (m)")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.grid(True, alpha=0.3)
    ax_path.legend(loc="upper right", fontsize=7)

    ax_err.plot(t, y, label="y (m)")
    ax_err.plot(t, [v - g["target_h_m"] for v in h], label="h − target (m)")
    ax_err.plot(t, yaw, label="yaw error (rad)")
    ax_err.set_ylabel("errors")
    ax_err.grid(True, alpha=0.3)
    ax_err.legend(fontsize=7)
    for k, lab in enumerate(("forward", "right", "down")):
        ax_sp.plot(t, [_num(s[k]) for s in sp], label=f"v {lab} (m/s)")
    ax_sp.set_xlabel("time since the first tick (s)")
    ax_sp.set_ylabel("setpoints")
    ax_sp.grid(True, alpha=0.3)
    ax_sp.legend(fontsize=7)
    start = 0
    for i in range(1, len(phases) + 1):
        if i == len(phases) or phases[i] != phases[start]:
            for ax in (ax_err, ax_sp):
                ax.axvspan(t[start], t[i - 1], color=_PHASE_COLOURS.get(phases[start], "k"),
                           alpha=0.08, lw=0)
            start = i
    outcome = result.get("outcome", "unknown")
    verdict = result.get("success")
    fig.suptitle(f"{folder.name}: {result.get('strategy', '?')}, outcome {outcome}"
                 + ("" if verdict is None else f", success {verdict}")
                 + f" ({len(decisions)} decisions, {len(ticks)} ticks)")
    fig.tight_layout()
    fig.savefig(out)
    return out
