"""Validate: perform the action with the tool in hand and read whether it worked.

The arm's backend judges the outcome (the simulator measures it physically; on
hardware an outcome sensor or the operator does). A tool that does not work fails
the attempt as ``failed`` and the tree falls through; a device fault also stops the
arm and ends the run.
"""

from __future__ import annotations

from py_trees.common import Status

from drivers.arm.protocol import ActionOutcome
from drivers.errors import DeviceFault
from executive import blackboard as bb
from executive.behaviours.device_steps import JobSteps, Step
from executive.records import AttemptOutcome, Blame
from scorers.candidate import Candidate
from scorers.errors import MacgyverError


class Validate(JobSteps):
    """Execute ``action`` with ``candidate``'s tool; write ``attempt_outcome``.

    - ``setup(devices=...)``: keeps the devices (it uses the arm).
    - ``initialise()``: starts the action.
    - ``update()``: polls it; RUNNING until the outcome is known; SUCCESS if it worked.
    - ``terminate(INVALID)``: cancels the action.
    """

    def __init__(self, *, name: str = "Validate", timeout: float | None = 120.0) -> None:
        super().__init__(name, read=(bb.ACTION, bb.CANDIDATE), write=(bb.ATTEMPT_OUTCOME,))
        self._timeout = timeout
        self._outcome: ActionOutcome | None = None

    def plan(self) -> list[Step]:
        """One step: execute the action."""
        arm = self.devices.arm
        action: str = self.board.get(bb.ACTION)
        candidate: Candidate = self.board.get(bb.CANDIDATE)
        self._outcome = None
        return [
            Step(
                description=f"{action} with {'+'.join(candidate.objects)}",
                start=lambda: arm.execute_action(action=action, tool=candidate.objects),
                device=arm.name,
                timeout=self._timeout,
                on_result=self._keep,
            )
        ]

    def _keep(self, outcome: ActionOutcome) -> None:
        self._outcome = outcome

    def succeeded(self) -> Status:
        """The action ran: SUCCESS if its outcome says it worked, else FAILURE."""
        assert self._outcome is not None
        outcome = self._outcome
        verdict = "success" if outcome.success else "failed"
        candidate: Candidate = self.board.get(bb.CANDIDATE)
        blame = None
        if not outcome.success and candidate.kind == "construction":
            # Its action part failed even with a handle, held this way; a substitute that
            # fails alone (too short, say) may still work with one, so it blames nothing.
            blame = Blame(role="work", object=candidate.objects[0], attachment=candidate.attachment)
        self.board.set(
            bb.ATTEMPT_OUTCOME,
            AttemptOutcome(
                outcome=verdict,
                reason=outcome.reason,
                blame=blame,
                measurements=dict(outcome.measurements),
            ),
        )
        self.feedback_message = f"{verdict}: {outcome.reason}"
        return Status.SUCCESS if outcome.success else Status.FAILURE

    def failed(self, error: MacgyverError, step: Step) -> Status:
        """The action could not be performed: ``failed``; a device fault ends the run."""
        reason = f"{step.description}: {error}"
        if isinstance(error, DeviceFault):
            self.record_fault(error, stop_arm=True)
            reason = f"device fault during {reason}"
        self.board.set(bb.ATTEMPT_OUTCOME, AttemptOutcome(outcome="failed", reason=reason))
        self.feedback_message = f"failed: {reason}"
        return Status.FAILURE
