"""The base of every behaviour that runs jobs: a plan of steps, one job each, never blocking.

Device commands, the ranker and the segmenter alike run as jobs (``drivers.jobs``).

A behaviour lists its :class:`Step` objects in :meth:`JobSteps.plan` (called by
``initialise()``, so the plan can depend on the blackboard: a construction has more
steps than a substitute). ``update()`` polls the current step's job; when it is done
the step's ``on_result`` gets its value and the next step's job starts in the same
tick (starting a job never blocks). A step whose job runs past its ``timeout`` is
cancelled and fails with :class:`~drivers.errors.DeviceTimeout`. Subclasses decide
what success and failure mean in :meth:`JobSteps.succeeded` and
:meth:`JobSteps.failed`.

Lifecycle, as py_trees calls it:

- ``setup(devices=...)``: once, before the first tick: keep the devices bundle.
- ``initialise()``: when the behaviour is ticked while not RUNNING: plan and start the
  first job.
- ``update()``: every tick: poll; RUNNING until the last step ended or one failed.
- ``terminate(new_status)``: when it ends or is preempted; on INVALID (preempted,
  aborted) the running job is cancelled.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import py_trees
from py_trees.common import Status

from drivers.errors import DeviceFault, DeviceTimeout
from drivers.jobs import Job
from drivers.registry import Devices
from executive import blackboard as bb
from executive.records import FaultRecord
from scorers.errors import ConfigError, MacgyverError


@dataclass(frozen=True)
class Step:
    """One job of a behaviour's plan.

    ``start`` starts the job (it must return at once); ``on_result`` receives its value
    (default: ignore it); ``device`` names who runs it, for timeout messages;
    ``timeout`` in seconds, None for none.
    """

    description: str
    start: Callable[[], Job[Any]]
    device: str
    timeout: float | None = None
    on_result: Callable[[Any], None] | None = None


class JobSteps(py_trees.behaviour.Behaviour):
    """Runs a plan of steps, one job at a time, polling without blocking."""

    def __init__(
        self, name: str, *, read: tuple[str, ...] = (), write: tuple[str, ...] = ()
    ) -> None:
        super().__init__(name=name)
        self._devices: Devices | None = None
        self._plan: list[Step] = []
        self._index = 0
        self._job: Job[Any] | None = None
        self._error: tuple[MacgyverError, Step] | None = None
        self._started = 0.0
        # Every device behaviour may record a fault and say why the run ends.
        common = (bb.FAULT, bb.END_REASON)
        self.board = bb.client(self, read=read, write=tuple(dict.fromkeys((*write, *common))))

    @property
    def devices(self) -> Devices:
        """The devices given at setup (ConfigError if setup was not called with them)."""
        if self._devices is None:
            raise ConfigError(
                f"behaviour {self.name!r} has no devices: call tree.setup(devices=...) first"
            )
        return self._devices

    def setup(self, **kwargs: Any) -> None:
        """Runs once before the first tick: keep ``devices`` (a drivers.registry.Devices).

        Raises ConfigError without them: a tree is set up to run, and it cannot run
        without devices (printing a tree needs no setup).
        """
        devices = kwargs.get("devices")
        if not isinstance(devices, Devices):
            raise ConfigError(
                f"behaviour {self.name!r}: setup needs devices=drivers.registry.Devices(...), "
                f"got {type(devices).__name__}"
            )
        self._devices = devices

    # -- what subclasses provide -------------------------------------------------------

    def plan(self) -> list[Step]:
        """The steps of this run of the behaviour (called by ``initialise()``)."""
        raise NotImplementedError

    def succeeded(self) -> Status:
        """Every step ended well: write results, set feedback, return the status."""
        return Status.SUCCESS

    def failed(self, error: MacgyverError, step: Step) -> Status:
        """A step failed with ``error``: record it and return the status (FAILURE)."""
        self.feedback_message = f"{step.description} failed: {error}"
        return Status.FAILURE

    # -- lifecycle -----------------------------------------------------------------------

    def initialise(self) -> None:
        """Ticked while not RUNNING: make the plan and start its first job."""
        self._plan = []
        self._index = 0
        self._job = None
        self._error = None
        try:
            self._plan = self.plan()
        except MacgyverError as error:
            self._error = (error, Step(description=self.name, start=_never, device=self.name))
            return
        self._start_current()

    def _start_current(self) -> None:
        if self._index >= len(self._plan):
            self._job = None
            return
        step = self._plan[self._index]
        self._started = time.monotonic()
        try:
            self._job = step.start()
        except MacgyverError as error:
            self._job = None
            self._error = (error, step)
            return
        self.feedback_message = f"{step.description} ({self._index + 1}/{len(self._plan)})"

    def update(self) -> Status:
        """Every tick: poll the current job; start the next when it ends; RUNNING until done."""
        while self._error is None and self._job is not None:
            step = self._plan[self._index]
            if not self._job.done():
                elapsed = time.monotonic() - self._started
                if step.timeout is not None and elapsed > step.timeout:
                    self._job.cancel()
                    timeout = DeviceTimeout(
                        device=step.device, operation=step.description, seconds=step.timeout
                    )
                    self._error = (timeout, step)
                    break
                self.feedback_message = (
                    f"{step.description} ({self._index + 1}/{len(self._plan)}, {elapsed:.1f} s)"
                )
                return Status.RUNNING
            try:
                value = self._job.result()
                if step.on_result is not None:
                    step.on_result(value)
            except MacgyverError as error:
                self._error = (error, step)
                break
            self._index += 1
            self._start_current()
        if self._error is not None:
            error, step = self._error
            return self.failed(error, step)
        return self.succeeded()

    def terminate(self, new_status: Status) -> None:
        """Ends or is preempted; on INVALID cancel the running job."""
        if new_status == Status.INVALID and self._job is not None and not self._job.done():
            self._job.cancel()
            self.feedback_message = f"cancelled: {self._job.description}"
        self._job = None

    # -- helpers for subclasses ------------------------------------------------------------

    def record_fault(self, error: DeviceFault, *, stop_arm: bool) -> None:
        """Write the fault to the blackboard (it ends the run); stop the arm when unsafe."""
        if stop_arm and self._devices is not None:
            self._devices.arm.stop()
        self.board.set(
            bb.FAULT,
            FaultRecord(device=error.device, operation=error.operation, message=str(error)),
        )
        self.board.set(bb.END_REASON, f"device fault: {error}")

    def end_run(self, reason: str) -> None:
        """Say why the run cannot go on (the tree fails after this behaviour)."""
        self.board.set(bb.END_REASON, reason)


def _never() -> Job[Any]:
    raise AssertionError("placeholder step never starts")
