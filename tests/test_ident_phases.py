"""The identification's phase table: one sequence, every phase reachable, a way back from each."""

from __future__ import annotations

import pytest

from flexhinge_ident.ident_phases import ACTIVE, TRANSITIONS, Phase, check_transition


def _reachable(start: Phase) -> set[Phase]:
    seen, todo = {start}, [start]
    while todo:
        for nxt in TRANSITIONS[todo.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def test_every_phase_is_reachable_and_every_run_ends():
    assert _reachable(Phase.WAIT_GRAPH) == set(Phase)
    for phase in Phase:
        assert _reachable(phase) & {Phase.DONE, Phase.FAILED}, phase


def test_a_run_that_changed_the_rig_restores_it_before_it_is_done():
    for phase in ACTIVE:
        assert Phase.RESTORE in TRANSITIONS[phase], phase
    assert [p for p in Phase if Phase.DONE in TRANSITIONS[p]] == [Phase.RESTORE]


def test_a_transition_outside_the_table_is_refused():
    assert check_transition(Phase.RUN, Phase.TAIL) is Phase.TAIL
    assert check_transition(Phase.RUN, Phase.RUN) is Phase.RUN
    with pytest.raises(RuntimeError, match="no transition from run to sync"):
        check_transition(Phase.RUN, Phase.SYNC)
    with pytest.raises(RuntimeError):
        check_transition(Phase.DONE, Phase.RESTORE)
    assert Phase.RUN == "run"  # the phases compare equal to their names (logs, tests)
