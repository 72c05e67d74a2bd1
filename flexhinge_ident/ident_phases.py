"""The phases of one identification run and the transitions between them (no rclpy).

`flexhinge_ident.ident_node.IdentNode` moves through these phases; this table is the whole
sequence in one place, and the node refuses a transition that is not in it:

``wait_graph``
    until every node the run needs is up (-> ``snapshot``; the graph timeout -> ``failed``);
``snapshot``
    reading the parameters of the plant, the holder and the dampers, to restore them later and to
    record them in the bag (-> ``configure``);
``configure``
    dampers off (partially open loop), the plant waits for the excitation (-> ``sync``; a
    real-time plant -> ``run`` at once);
``sync``
    until the first sample the plant flags ``STATUS_WAITS_FOR_EXCITATION``: the recording starts
    there (-> ``run``);
``run``
    the chirps at each deflection, setpoint moves and settling (`IdentSequence`) (-> ``tail``
    when the sequence ends or the plant trips);
``tail``
    a short record after the last chirp (-> ``restore``);
``restore``
    the bag finished, ``required_commands``, dampers and setpoint put back as they were found
    (-> ``done``, or ``failed`` if anything went wrong on the way).

A failure or SIGINT / SIGTERM in any phase after ``wait_graph`` goes to ``restore`` first, so an
interrupted run leaves the rig as it was found.
"""

from __future__ import annotations

import enum

__all__ = ["ACTIVE", "ANSWERING", "TRANSITIONS", "Phase", "check_transition"]


class Phase(enum.StrEnum):
    """A phase of the identification run (compares equal to its name)."""

    WAIT_GRAPH = "wait_graph"
    SNAPSHOT = "snapshot"
    CONFIGURE = "configure"
    SYNC = "sync"
    RUN = "run"
    TAIL = "tail"
    RESTORE = "restore"
    DONE = "done"
    FAILED = "failed"


#: phases in which the rig has (or may have) been changed by the run
ACTIVE = frozenset({Phase.SNAPSHOT, Phase.CONFIGURE, Phase.SYNC, Phase.RUN, Phase.TAIL})
#: phases in which the node answers the plant's samples: from when the plant waits for its
#: excitation until the restore has taken it out (answers before would only load the plant)
ANSWERING = frozenset({Phase.SYNC, Phase.RUN, Phase.TAIL, Phase.RESTORE})

TRANSITIONS: dict[Phase, frozenset[Phase]] = {
    Phase.WAIT_GRAPH: frozenset({Phase.SNAPSHOT, Phase.RESTORE, Phase.FAILED}),
    Phase.SNAPSHOT: frozenset({Phase.CONFIGURE, Phase.RESTORE, Phase.FAILED}),
    Phase.CONFIGURE: frozenset({Phase.SYNC, Phase.RUN, Phase.RESTORE, Phase.FAILED}),
    Phase.SYNC: frozenset({Phase.RUN, Phase.RESTORE, Phase.FAILED}),
    Phase.RUN: frozenset({Phase.TAIL, Phase.RESTORE, Phase.FAILED}),
    Phase.TAIL: frozenset({Phase.RESTORE, Phase.FAILED}),
    Phase.RESTORE: frozenset({Phase.DONE, Phase.FAILED}),
    Phase.DONE: frozenset(),
    Phase.FAILED: frozenset(),
}
"""Phase -> the phases it may go to (``failed`` is reachable from every unfinished phase)."""


def check_transition(current: Phase, new: Phase) -> Phase:
    """``new`` if the run may go there from ``current`` (staying is allowed), else raise.

    Raises
    ------
    RuntimeError
        The transition is not in `TRANSITIONS`: a bug in the sequence, never a user error.
    """
    if new != current and new not in TRANSITIONS[current]:
        raise RuntimeError(f"identification: no transition from {current} to {new}")
    return new
