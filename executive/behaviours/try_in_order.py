"""Try the ranking in order: one attempt subtree, re-run per candidate until one works.

Why a loop decorator rather than a selector of one subtree per rank: the ranking is
only known after scoring, so a selector would have to be grafted into the tree at
run time with ~100 children (nP2 constructions plus substitutes); the tree's shape
would change mid-run, ``executive tree`` could not show it, and a monitor would see
nodes appear. Here the tree is static: one attempt subtree (build, validate; on
failure tear down), and this decorator feeds it the next candidate through the
``candidate`` key each time it fails. The attempt history is data (``attempts``), not
structure. After a failure the candidates not tried yet are re-ordered so that those
needing an object the failure blamed come last (:mod:`executive.behaviours.postpone`).
It stops at the first success, after ``max_attempts`` attempts, when the
ranking is exhausted, or when a device fault was recorded (the arm was stopped).
With ``go_on`` (the simulator trials: which candidates work, not only the first), a
success does not stop it: the first success is the solution and the loop goes on to
``max_attempts`` or the ranking's end; the child must then leave the workspace clear
after a success as after a failure.
"""

from __future__ import annotations

import time
from typing import Any

import py_trees
from py_trees.common import Status

from executive import blackboard as bb
from executive.behaviours.item_loop import ItemLoop
from executive.behaviours.postpone import Suspects
from executive.records import Attempt, AttemptOutcome, Outcome
from scorers.candidate import Candidate


class TryInOrder(ItemLoop):
    """Loop over ``ranking``; the child gets ``candidate``; records one Attempt per candidate.

    The child must write ``attempt_outcome`` (Build and Validate do) and return SUCCESS
    when the candidate worked, FAILURE once it has been torn down.
    """

    def __init__(
        self,
        *,
        name: str = "Try the ranking in order",
        child: py_trees.behaviour.Behaviour,
        max_attempts: int | None = None,
        postpone: bool = True,
        go_on: bool = False,
    ) -> None:
        if max_attempts is not None and max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1 or None, got {max_attempts}")
        super().__init__(name=name, child=child, source=bb.RANKING, target=bb.CANDIDATE)
        self.max_attempts = max_attempts
        self.postpone = postpone
        self.go_on = go_on
        self.suspects = Suspects()
        self.board.register_key(key=bb.ATTEMPT_OUTCOME, access=py_trees.common.Access.WRITE)
        for key in (bb.ATTEMPTS, bb.SOLUTION, bb.END_REASON):
            self.board.register_key(key=key, access=py_trees.common.Access.WRITE)
        self.board.register_key(key=bb.FAULT, access=py_trees.common.Access.READ)
        self._started = 0.0

    def describe(self, item: Any) -> str:
        """The candidate's label."""
        return item.label()

    def initialise(self) -> None:
        """A fresh ranking: nothing blamed yet."""
        self.suspects = Suspects()
        super().initialise()

    def _postpone_suspects(self, outcome: AttemptOutcome) -> None:
        """Blame what the failure points at; re-order the candidates not tried yet."""
        self.suspects.blame(outcome.blame)
        if self.postpone:
            done = self.items[: self.index + 1]
            self.items = (*done, *self.suspects.reorder(self.items[self.index + 1 :]))

    def started_item(self, item: Candidate) -> None:
        """A new candidate: clear the previous outcome, start its clock."""
        self.board.set(bb.ATTEMPT_OUTCOME, None)
        self._started = time.monotonic()

    def _record(
        self,
        item: Candidate,
        *,
        outcome: Outcome,
        reason: str,
        written: AttemptOutcome | None = None,
    ) -> Attempt:
        attempt = Attempt(
            rank=item.rank,
            kind=item.kind,
            objects=item.objects,
            outcome=outcome,
            reason=reason,
            seconds=time.monotonic() - self._started,
            attachment=item.attachment,
            score=item.score,
            measurements=dict(written.measurements) if written is not None else {},
        )
        bb.append(self.board, bb.ATTEMPTS, attempt)
        return attempt

    def after_item(self, item: Candidate, child: Status) -> Status:
        """Record the attempt; stop on success (unless ``go_on``), fault or max_attempts,
        else go on."""
        written: AttemptOutcome | None = bb.get(self.board, bb.ATTEMPT_OUTCOME)
        if child == Status.SUCCESS:
            reason = written.reason if written is not None else "the attempt succeeded"
            self._record(item, outcome="success", reason=reason, written=written)
            if bb.get(self.board, bb.SOLUTION) is None:
                self.board.set(bb.SOLUTION, item)
                self.board.set(bb.END_REASON, f"{item.label()} worked")
            self.feedback_message = f"success with {item.label()}"
            if not self.go_on:
                return Status.SUCCESS
        else:
            if written is None or written.outcome == "success":
                # Validate succeeded but teardown or something after it failed the subtree.
                written = AttemptOutcome(
                    outcome="failed", reason="the attempt failed after validation"
                )
            self._record(item, outcome=written.outcome, reason=written.reason, written=written)
            self._postpone_suspects(written)
        solved = bb.get(self.board, bb.SOLUTION) is not None
        tried = len(bb.get(self.board, bb.ATTEMPTS, ()))
        if bb.get(self.board, bb.FAULT) is not None:
            self.feedback_message = f"stopped by a device fault during {item.label()}"
            return Status.FAILURE
        if self.max_attempts is not None and tried >= self.max_attempts:
            if not solved:
                self.board.set(
                    bb.END_REASON,
                    f"stopped after {tried} attempts (max attempts {self.max_attempts}); "
                    "none worked",
                )
            self.feedback_message = f"max attempts ({self.max_attempts}) reached"
            return Status.SUCCESS if solved else Status.FAILURE
        if self.next_item():
            self.feedback_message = f"going on to {self.describe(self.current)}"
            if not solved:
                self.feedback_message = f"falling through to {self.describe(self.current)}"
            return Status.RUNNING
        return self.exhausted()

    def exhausted(self) -> Status:
        """The ranking's end: every candidate failed (or there were none), or, going
        on after a success, the solution stands."""
        if bb.get(self.board, bb.SOLUTION) is not None:
            self.feedback_message = f"tried all {len(self.items)} candidates"
            return Status.SUCCESS
        reason = f"the ranking is exhausted: all {len(self.items)} candidates failed"
        if not self.items:
            reason = "the ranking is empty"
        self.board.set(bb.END_REASON, reason)
        self.feedback_message = reason
        return Status.FAILURE

    def interrupted(self, item: Candidate) -> None:
        """Preempted mid-attempt (an abort): the attempt is recorded as failed."""
        self._record(item, outcome="failed", reason="interrupted: the run was aborted")
