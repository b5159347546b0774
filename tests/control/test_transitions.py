"""The transition table as data: well-formed, complete, and rendered for the docs."""

from __future__ import annotations

import numpy as np
import pytest

from companion.control import ABORT_REASONS, Phase, Reason
from companion.control.phases import GateCheck
from companion.control.transitions import (
    ACTIVE,
    COMPILED,
    GATE_CONDS,
    HELD_CONDS,
    N_PHASE_ROWS,
    TRANSITIONS,
    Cond,
    table_markdown,
)


def test_every_abort_reason_is_reachable():
    """Each abort reason but INVALID_STATE labels at least one row leading to ABORT."""
    reasons = {r.reason for r in TRANSITIONS if r.target == Phase.ABORT}
    assert reasons == set(ABORT_REASONS) - {Reason.INVALID_STATE}


def test_aborts_only_go_to_abort():
    """Rows with an abort reason lead to ABORT, others never do."""
    for r in TRANSITIONS:
        assert (r.target == Phase.ABORT) == r.reason.is_abort


def test_terminal_phases_have_no_rows():
    """LANDED and HANDBACK are terminal: no row leaves them."""
    for r in TRANSITIONS:
        assert not r.sources & {Phase.LANDED, Phase.HANDBACK}


def test_every_active_phase_can_abort_and_abort_completes():
    """Every active phase has a pilot-abort row; ABORT → CLIMB_OUT → HANDBACK exist."""
    for ph in ACTIVE:
        assert any(ph in r.sources and r.reason == Reason.PILOT_ABORT for r in TRANSITIONS)
    assert any(r.sources == {Phase.ABORT} and r.target == Phase.CLIMB_OUT for r in TRANSITIONS)
    assert any(r.sources == {Phase.CLIMB_OUT} and r.target == Phase.HANDBACK
               for r in TRANSITIONS)


def test_every_phase_is_reachable_from_idle():
    """Every phase is reachable from IDLE through the table."""
    seen, frontier = {Phase.IDLE}, [Phase.IDLE]
    while frontier:
        ph = frontier.pop()
        for r in TRANSITIONS:
            if ph in r.sources and r.target not in seen:
                seen.add(r.target)
                frontier.append(r.target)
    assert seen == set(Phase)


def test_gate_conditions_line_up_with_gate_checks():
    """The gate conditions and timers are in GateCheck order."""
    assert [c.name.removeprefix("GATE_") for c in GATE_CONDS] == [g.name for g in GateCheck]
    assert [c.name.removeprefix("HELD_") for c in HELD_CONDS] == [g.name for g in GateCheck]


def _first_match_reference(phase: int, cond: np.ndarray):
    """Plain-Python first-match over the table, for checking the compiled form."""
    if phase >= len(Phase):
        return Phase.ABORT, Reason.INVALID_STATE
    for r in TRANSITIONS:
        if Phase(phase) in r.sources and all(bool(cond[lit.cond]) == lit.value
                                             for lit in r.when):
            return r.target, r.reason
    return Phase(phase), Reason.NONE


@pytest.mark.parametrize("seed", range(5))
def test_compiled_table_equals_first_match(seed):
    """The one-matrix-product evaluation picks the same row as a first-match loop."""
    rng = np.random.default_rng(seed)
    n = 2000
    phases = rng.integers(0, len(Phase) + 3, n)
    cond = rng.random((len(Cond), n)) < rng.random((len(Cond), 1))
    onehot = np.zeros((N_PHASE_ROWS, n), dtype=bool)
    onehot[np.minimum(phases, len(Phase)), np.arange(n)] = True
    row = (COMPILED.coef @ np.concatenate([onehot, cond])).min(0).astype(int)
    for i in range(n):
        ref = _first_match_reference(int(phases[i]), cond[:, i])
        assert (COMPILED.target[row[i]], COMPILED.reason[row[i]]) == ref


def test_markdown_lists_every_row_group():
    """The rendered table names every reason that appears in the table."""
    md = table_markdown()
    for r in {r.reason for r in TRANSITIONS}:
        assert r.name in md
