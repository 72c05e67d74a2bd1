"""The one error type of the bag tools: a file and what is wrong with it."""

from __future__ import annotations

from pathlib import Path

__all__ = ["BagError"]


class BagError(ValueError):
    """A bag (or a file given as one) that cannot be read or written.

    Parameters
    ----------
    path : str or Path
        The file or directory at fault.
    problem : str
        What is wrong, in words a user can act on.

    Notes
    -----
    ``str(err)`` is ``"<path>: <problem>"``: the bag commands print exactly that, one line, with
    no traceback.  It is a `ValueError`, so a node that cannot open its bag at start-up ends
    with that one line too (`flexhinge_runtime.node_runtime.spin_nodes`).
    """

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")
