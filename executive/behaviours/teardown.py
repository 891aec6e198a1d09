"""Teardown: release the failed tool and put the workspace back before the next attempt.

Runs after a failed attempt. When a device fault ended the attempt it does nothing
(the arm was stopped; moving it again is not safe) and the run ends. When teardown
itself fails the workspace is in an unknown state, so that too stops the arm and ends
the run rather than building the next candidate on top of the wreck.
"""

from __future__ import annotations

from py_trees.common import Status

from drivers.errors import DeviceFault
from executive import blackboard as bb
from executive.behaviours.device_steps import JobSteps, Step
from executive.records import FaultRecord
from scorers.errors import MacgyverError


class Teardown(JobSteps):
    """Release what is held, then reset the workspace.

    - ``setup(devices=...)``: keeps the devices (it uses the arm).
    - ``initialise()``: starts the release (or nothing after a device fault).
    - ``update()``: polls; RUNNING until the workspace is reset.
    - ``terminate(INVALID)``: cancels the running motion.
    """

    def __init__(
        self,
        *,
        name: str = "Tear down",
        release_timeout: float | None = 30.0,
        reset_timeout: float | None = 60.0,
    ) -> None:
        super().__init__(name, read=(bb.FAULT,))
        self._release_timeout = release_timeout
        self._reset_timeout = reset_timeout
        self._skipped = False

    def plan(self) -> list[Step]:
        """Release, reset; nothing when a fault was recorded."""
        self._skipped = bb.get(self.board, bb.FAULT) is not None
        if self._skipped:
            return []
        arm = self.devices.arm
        return [
            Step(
                description="release the tool",
                start=arm.release,
                device=arm.name,
                timeout=self._release_timeout,
            ),
            Step(
                description="reset the workspace",
                start=arm.reset_workspace,
                device=arm.name,
                timeout=self._reset_timeout,
            ),
        ]

    def succeeded(self) -> Status:
        """Ready for the next candidate (FAILURE when skipped after a fault)."""
        if self._skipped:
            self.feedback_message = "skipped: a device fault stopped the arm"
            return Status.FAILURE
        self.feedback_message = "workspace reset"
        return Status.SUCCESS

    def failed(self, error: MacgyverError, step: Step) -> Status:
        """The workspace is unknown: stop the arm and end the run."""
        if isinstance(error, DeviceFault):
            self.record_fault(error, stop_arm=True)
        else:
            self.devices.arm.stop()
            self.board.set(
                bb.FAULT,
                FaultRecord(
                    device=self.devices.arm.name, operation=step.description, message=str(error)
                ),
            )
            self.end_run(f"teardown failed, the workspace is in an unknown state: {error}")
        self.feedback_message = f"{step.description} failed: {error}"
        return Status.FAILURE
