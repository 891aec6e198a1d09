"""Which candidate next: rank order, with candidates that lean on a blamed object postponed.

A failed attempt tells more than "this candidate failed". When a construction was built,
ran and did not work, its action part held that way was most likely at fault (a coin's
edge too thick to slide under the pancake fails the coin in pliers' jaws as surely as
the coin in tongs'); the same part joined another way (a foam block pierced by a
screwdriver rather than squeezed in pliers) is a fresh idea. When the hand could not
pick the held object twice, every candidate held by it will likely fail the same way;
one missed pick may be chance (a neighbour in the way of one grip, a slip), and the
next candidate held by that object tries again. A substitute that fails alone blames
nothing: it may only be too short, which is what a handle is for. After each failure
the candidates still to try are re-ordered, stably: those that need a blamed object in
the role it failed in go after all the others. Nothing is dropped, so a ranking is
still tried to the end when nothing else works; only the order changes, and the
attempt history keeps each candidate's original rank.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

from executive.records import Blame
from scorers.candidate import Candidate

#: Failed picks of one object after which the candidates held by it wait.
MISSED_PICKS = 2


@dataclass
class Suspects:
    """The objects failed attempts blamed, by role."""

    working_ends: set[tuple[str, str | None]] = field(default_factory=set)
    missed_picks: Counter[str] = field(default_factory=Counter)

    def blame(self, blame: Blame | None) -> None:
        """Remember one failure's blame (None: it pointed at nothing in particular)."""
        if blame is None:
            return
        if blame.role == "work":
            self.working_ends.add((blame.object, blame.attachment))
        else:
            self.missed_picks[blame.object] += 1

    @property
    def unholdable(self) -> set[str]:
        """The objects the hand failed to pick often enough to stop counting on them."""
        return {name for name, misses in self.missed_picks.items() if misses >= MISSED_PICKS}

    def suspected(self, candidate: Candidate) -> bool:
        """Whether ``candidate`` needs a blamed object in the role it was blamed for."""
        working_end = (candidate.objects[0], candidate.attachment)
        return working_end in self.working_ends or candidate.objects[-1] in self.unholdable

    def reorder(self, remaining: Iterable[Candidate]) -> list[Candidate]:
        """``remaining`` with the unsuspected first, each group in its original order."""
        remaining = list(remaining)
        fresh = [c for c in remaining if not self.suspected(c)]
        return fresh + [c for c in remaining if self.suspected(c)]
