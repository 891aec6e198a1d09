"""Scan one object with the SCiO; leave it out with a warning when scanning keeps failing.

The tree wraps :class:`Scan` in a py_trees ``Retry`` (three tries: the first and two
retries) under a selector whose fallback is :class:`LeaveOut`, and runs that for each
segmented object (``scan_target``). Scanning is safe to retry, so a SCiO fault here
(timeout, error reply, bad spectrum) fails the scan, never the run.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import py_trees
from py_trees.common import Status

from drivers.errors import ScanFailed
from drivers.scio.protocol import SPECTRUM_LENGTH, SpectrumReading
from executive import blackboard as bb
from executive.behaviours.device_steps import JobSteps, Step
from executive.records import Observation
from scorers.errors import MacgyverError


def check_reading(reading: SpectrumReading, *, target: str) -> np.ndarray:
    """The reading's spectrum as (331,) float64, or ScanFailed saying what is wrong."""
    spectrum = np.asarray(reading.spectrum, dtype=np.float64)
    if spectrum.shape != (SPECTRUM_LENGTH,):
        raise ScanFailed(
            target=target,
            detail=f"the spectrum has shape {spectrum.shape}, expected ({SPECTRUM_LENGTH},)",
        )
    bad = np.flatnonzero(~np.isfinite(spectrum))
    if bad.size:
        raise ScanFailed(
            target=target,
            detail=f"{bad.size} of {SPECTRUM_LENGTH} values are NaN or infinite "
            f"(first at index {int(bad[0])})",
        )
    return spectrum


class Scan(JobSteps):
    """Scan ``scan_target`` ``scans`` times (after a white reference when one is due).

    Appends the object, with its spectra, to ``observations``; on failure writes
    ``scan_error`` and returns FAILURE (the enclosing Retry tries again).

    - ``setup(devices=...)``: keeps the devices (it uses the SCiO).
    - ``initialise()``: reads the target, starts the white reference or the first scan.
    - ``update()``: polls the current job; RUNNING until the last scan ended.
    - ``terminate(INVALID)``: cancels the running scan.
    """

    def __init__(
        self,
        *,
        name: str = "Scan with SCiO",
        scans: int = 1,
        scan_timeout: float | None = 5.0,
        white_reference_timeout: float | None = 10.0,
    ) -> None:
        if scans < 1:
            raise ValueError(f"scans per object must be >= 1, got {scans}")
        super().__init__(name, read=(bb.SCAN_TARGET,), write=(bb.OBSERVATIONS, bb.SCAN_ERROR))
        self._scans = scans
        self._scan_timeout = scan_timeout
        self._white_reference_timeout = white_reference_timeout
        self._target: Observation | None = None
        self._spectra: list[np.ndarray] = []

    def plan(self) -> list[Step]:
        """A white reference if due, then the scans."""
        scio = self.devices.scio
        target: Observation = self.board.get(bb.SCAN_TARGET)
        self._target = target
        self._spectra = []
        steps = []
        if scio.status().needs_white_reference:
            steps.append(
                Step(
                    description=f"white reference on {scio.name}",
                    start=scio.white_reference,
                    device=scio.name,
                    timeout=self._white_reference_timeout,
                )
            )
        for index in range(self._scans):
            steps.append(
                Step(
                    description=f"scan {target.name} ({index + 1} of {self._scans})",
                    start=lambda: scio.scan(target=target.ref()),
                    device=scio.name,
                    timeout=self._scan_timeout,
                    on_result=self._keep_reading,
                )
            )
        return steps

    def _keep_reading(self, reading: SpectrumReading) -> None:
        assert self._target is not None
        self._spectra.append(check_reading(reading, target=self._target.name))

    def succeeded(self) -> Status:
        """Append the scanned object to ``observations``."""
        assert self._target is not None
        scanned = dataclasses.replace(self._target, spectra=np.stack(self._spectra))
        bb.append(self.board, bb.OBSERVATIONS, scanned)
        self.feedback_message = f"scanned {scanned.name} ({len(self._spectra)} spectra)"
        return Status.SUCCESS

    def failed(self, error: MacgyverError, step: Step) -> Status:
        """Write ``scan_error``; FAILURE lets the Retry decorator try again."""
        self.board.set(bb.SCAN_ERROR, str(error))
        self.feedback_message = f"{step.description} failed: {error}"
        return Status.FAILURE


class LeaveOut(py_trees.behaviour.Behaviour):
    """Leave ``scan_target`` out of the ranking with a warning (its scans all failed).

    Instant: ``update()`` appends to ``warnings`` and returns SUCCESS, so the scan loop
    goes on with the next object.
    """

    def __init__(self, *, name: str = "Leave object out", tries: int) -> None:
        super().__init__(name=name)
        self._tries = tries
        self.board = bb.client(self, read=(bb.SCAN_TARGET, bb.SCAN_ERROR), write=(bb.WARNINGS,))

    def update(self) -> Status:
        """Every tick it runs: record the warning and succeed."""
        target: Observation = self.board.get(bb.SCAN_TARGET)
        last = bb.get(self.board, bb.SCAN_ERROR, "no error recorded")
        warning = (
            f"left {target.name!r} out of the ranking: {self._tries} scans failed (last: {last})"
        )
        bb.append(self.board, bb.WARNINGS, warning)
        self.feedback_message = warning
        return Status.SUCCESS
