"""The candidate record: one ranked way of doing an action, from the ranker to the attempt.

:func:`scorers.ranking.rank_candidates` returns these, best first; the executive's tree
keeps the same records on its blackboard (``candidates``, ``ranking``, ``candidate``,
``solution``), so what ``executive rank --json`` and ``executive run --json`` print of a
candidate is one form, :meth:`Candidate.to_json`.

This module imports nothing heavy (no numpy, no scipy): the tree, the monitors and the
replay read it without loading the scorers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from scorers.attachment import AttachmentPoint

CandidateKind = Literal["substitute", "construction"]


@dataclass(frozen=True)
class Candidate:
    """A ranked way of doing the action: a substitute (one object) or a construction.

    ``objects`` is ``(object,)`` for a substitute and ``(action_part, handle, ...)`` for
    a construction. ``rank`` counts from 1 in the ranker's order. ``score`` is the
    arbitration score (-inf: not to be tried), ``objective`` the Phi it came from (None
    from a ranker that gives none), ``terms`` the objective's parts (phi shape,
    material, attachment; None when not applicable). ``attachment`` is how a
    construction's parts join ("pierce", "grasp", "magnetic"; the joints of a longer
    chain joined by "+"), ``attachment_points`` where, each in the frame of its object's
    cloud. ``why_infeasible`` says why an infeasible candidate is not to be tried.
    """

    rank: int
    kind: CandidateKind
    objects: tuple[str, ...]
    score: float
    objective: float | None = None
    terms: Mapping[str, float | None] = field(default_factory=dict)
    attachment: str | None = None
    attachment_points: tuple[AttachmentPoint, ...] = ()
    feasible: bool = True
    why_infeasible: str | None = None

    @property
    def held(self) -> str:
        """The object the hand holds: the substitute, or a construction's last handle part."""
        return self.objects[-1]

    def label(self) -> str:
        """A short human name: "#2 construction foam_strip+stick (pierce)"."""
        how = f" ({self.attachment})" if self.attachment else ""
        return f"#{self.rank} {self.kind} {'+'.join(self.objects)}{how}"

    def to_json(self, rank: int | None = None) -> dict[str, Any]:
        """The candidate as ``executive rank --json`` and ``executive run --json`` print it.

        Scores are rounded to 6 decimals and points to 5; NaN and infinities become
        null. ``rank`` replaces the candidate's own (callers that number a list).
        """
        return {
            "rank": self.rank if rank is None else rank,
            "kind": self.kind,
            "objects": list(self.objects),
            "score": finite_or_none(self.score),
            "terms": {str(name): finite_or_none(value) for name, value in self.terms.items()},
            "attachment": self.attachment,
            "attachment_points": [
                {"object": point.object, "point": [round(float(v), 5) for v in point.point]}
                for point in self.attachment_points
            ],
            "feasible": self.feasible,
            "why_infeasible": self.why_infeasible,
        }


def attachment_name(types: Sequence[str]) -> str | None:
    """The ``attachment`` of a chain of joints: "pierce", "magnetic+magnetic", or None."""
    return "+".join(types) if types else None


def finite_or_none(value: float | None) -> float | None:
    """``value`` rounded to 6 decimals, or None when it is None, NaN or infinite."""
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), 6)
