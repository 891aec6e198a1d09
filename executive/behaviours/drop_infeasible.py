"""DropInfeasible: the ranking to try is the scored candidates less those that cannot be built.

The arbitration itself (the strategy: direct comparison, rule-based, substitution-based)
runs inside the ranker, behind ``Score``: the candidates arrive already ordered. This
step drops what cannot be built (infeasible, or a score of minus infinity, as Psi_rule
gives constructions it rejects), keeps the ranker's order and ranks, and optionally caps
how many are kept. An empty ranking ends the run.
"""

from __future__ import annotations

import math

import py_trees
from py_trees.common import Status

from executive import blackboard as bb
from scorers.candidate import Candidate


class DropInfeasible(py_trees.behaviour.Behaviour):
    """Write ``ranking``: the feasible ``candidates`` in order (at most ``keep``).

    Instant: ``update()`` does the work in one tick (a filter over ~100 entries) and
    returns SUCCESS, or FAILURE with ``end_reason`` when nothing is feasible.
    """

    def __init__(self, *, name: str = "Drop infeasible", keep: int | None = None) -> None:
        super().__init__(name=name)
        if keep is not None and keep < 1:
            raise ValueError(f"keep must be >= 1 or None, got {keep}")
        self._keep = keep
        self.board = bb.client(self, read=(bb.CANDIDATES,), write=(bb.RANKING, bb.END_REASON))

    def update(self) -> Status:
        """Filter and write the ranking; say what is on top."""
        candidates: tuple[Candidate, ...] = bb.get(self.board, bb.CANDIDATES, ())
        feasible = [entry for entry in candidates if entry.feasible and math.isfinite(entry.score)]
        if self._keep is not None:
            feasible = feasible[: self._keep]
        self.board.set(bb.RANKING, tuple(feasible))
        if not feasible:
            reason = f"none of the {len(candidates)} candidates is feasible"
            self.board.set(bb.END_REASON, reason)
            self.feedback_message = reason
            return Status.FAILURE
        top = feasible[0]
        self.feedback_message = (
            f"{len(feasible)} of {len(candidates)} feasible; top: {top.label()} ({top.score:.3f})"
        )
        return Status.SUCCESS
