"""Pure, vectorised control core of linelander (numpy only; pydantic for the gating table).

One implementation, two uses: the companion service calls these functions with a batch of
one at 50 Hz, the envelope study with 10^4–10^5 trajectories. Nothing here does I/O, reads a
clock or keeps global state; time comes in as ``t_s``.

* :mod:`~companion.control.estimator` — LiDAR cable pose + attitude → cable-frame state.
* :mod:`~companion.control.hlpc` — the high-level position controller (PD y, PD yaw, P h).
* :mod:`~companion.control.transitions` — THE transition table (data).
* :mod:`~companion.control.landing` — ``step``: state machine (DLS/TSLS) + HLPC.
* :mod:`~companion.control.params` — every threshold, validated.
* :mod:`~companion.control.success` — the landing success function.
* :mod:`~companion.control.gating` — the gating-table file model (pydantic; imported on
  first use of one of its names, so ``import companion.control`` stays numpy-only).
* :mod:`~companion.control.panel` — reason texts and the gate checklist for the panel.
"""

from companion.control.errors import ControlError, GatingTableError, ParameterError
from companion.control.estimator import (
    CableFrameState,
    CableMeasurement,
    EstimatorParams,
    EstimatorState,
    Telemetry,
    estimate,
    init_estimator,
    level_measurement,
)
from companion.control.hlpc import (
    HLPCInput,
    HLPCOutput,
    HLPCParams,
    HLPCState,
    HLPCTarget,
    hlpc_step,
    init_hlpc,
)
from companion.control.landing import (
    LandingOutputs,
    LandingState,
    Observations,
    init_state,
    observations,
    step,
)
from companion.control.panel import GateItem, describe_transition, gate_checklist, hold_message
from companion.control.params import AbortParams, GateParams, LandingParams
from companion.control.phases import (
    ABORT_REASONS,
    GateCheck,
    HandbackMode,
    Phase,
    Reason,
    Strategy,
)
from companion.control.success import (
    SuccessCheck,
    SuccessResult,
    Tolerances,
    describe_result,
    failed_checks,
    landing_success,
    score_touchdown,
)
from companion.control.transitions import TRANSITIONS, table_markdown

__all__ = [
    "ABORT_REASONS",
    "TRANSITIONS",
    "AbortParams",
    "CableFrameState",
    "CableMeasurement",
    "ControlError",
    "EstimatorParams",
    "EstimatorState",
    "GateCheck",
    "GateItem",
    "GateLimits",
    "GateParams",
    "GatingTable",
    "GatingTableError",
    "HLPCInput",
    "HLPCOutput",
    "HLPCParams",
    "HLPCState",
    "HLPCTarget",
    "HandbackMode",
    "LandingOutputs",
    "LandingParams",
    "LandingState",
    "Observations",
    "ParameterError",
    "Phase",
    "Reason",
    "Strategy",
    "SuccessCheck",
    "SuccessResult",
    "TargetZone",
    "Telemetry",
    "Tolerances",
    "describe_result",
    "describe_transition",
    "dump_gating_table",
    "estimate",
    "failed_checks",
    "gate_checklist",
    "hlpc_step",
    "hold_message",
    "init_estimator",
    "init_hlpc",
    "init_state",
    "landing_success",
    "level_measurement",
    "load_gating_table",
    "observations",
    "score_touchdown",
    "step",
    "table_markdown",
]

_GATING_NAMES = frozenset({"GateLimits", "GatingTable", "TargetZone", "dump_gating_table",
                           "load_gating_table"})


def __getattr__(name: str) -> object:
    """Lazy access to the gating-table names (their module imports pydantic)."""
    if name in _GATING_NAMES:
        from companion.control import gating

        return getattr(gating, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
