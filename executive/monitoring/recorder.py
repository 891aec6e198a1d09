"""A run's recording: every snapshot and event as one JSON line each.

The file (``runs/<timestamp>.jsonl`` by default) holds, in order:

- a header: ``{"type": "header", "format": "macgyver.recording/1", "snapshot_schema":
  "macgyver.snapshot/1", "run_id", "robot", "action", "started_at"}``;
- snapshots: ``{"type": "snapshot", "time", "snapshot": {...}}``;
- events: ``{"type": "event", "time", "kind", "data"}`` with kind one of
  :data:`EVENT_KINDS` (an attempt started or ended, a device fault, an operator
  command with its source, the run's end with its outcome, ...).

Lines are written by a background thread (a tick only queues them) and flushed as the
queue empties, so a crash loses at most the last few lines; :func:`read_recording`
reads a file back (the replay's input).
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from executive.monitoring.snapshot import SCHEMA, TOP, ranking_entry_json
from executive.records import Attempt, FaultRecord
from scorers.candidate import Candidate
from scorers.errors import InputError

FORMAT = "macgyver.recording/1"
EVENT_KINDS = (
    "ranking",
    "attempt_started",
    "attempt_ended",
    "device_fault",
    "warning",
    "operator_command",
    "paused",
    "resumed",
    "abort",
    "run_ended",
)
# RunEvent kinds that are recorded under another name.
_RENAMED = {"fault": "device_fault"}


def default_recording_path(*, directory: Path = Path("runs"), now: float | None = None) -> Path:
    """``runs/<UTC timestamp>.jsonl`` ("runs/20261213T081502Z.jsonl")."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(time.time() if now is None else now))
    return directory / f"{stamp}.jsonl"


def event_data(kind: str, data: Any) -> Any:
    """A RunEvent's data as JSON values (the ranking as its size and top entries)."""
    if kind == "ranking":
        ranking = tuple(data)
        return {"size": len(ranking), "top": [ranking_entry_json(e) for e in ranking[:TOP]]}
    if isinstance(data, Candidate):
        return ranking_entry_json(data)
    if isinstance(data, Attempt):
        return data.to_json()
    if isinstance(data, FaultRecord):
        return {"device": data.device, "operation": data.operation, "message": data.message}
    if data is None or isinstance(data, bool | int | float | str | dict | list):
        return data
    return str(data)


class Recorder:
    """Writes a recording (see the module docstring); :meth:`close` flushes and closes."""

    def __init__(
        self, path: Path, *, run_id: str, robot: str, action: str, started_at: float
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._file: IO[str] = self.path.open("w", encoding="utf-8")
        except OSError as error:
            raise InputError(f"{self.path}: cannot write the recording: {error}") from error
        self._queue: queue.SimpleQueue[dict[str, Any] | None] = queue.SimpleQueue()
        self._closed = False
        self.lines = 0
        self._thread = threading.Thread(target=self._work, name="run-recorder", daemon=True)
        self._thread.start()
        self._put(
            {
                "type": "header",
                "format": FORMAT,
                "snapshot_schema": SCHEMA,
                "run_id": run_id,
                "robot": robot,
                "action": action,
                "started_at": round(started_at, 3),
            }
        )

    def _put(self, line: dict[str, Any]) -> None:
        if not self._closed:
            self._queue.put(line)

    def snapshot(self, snapshot: dict[str, Any]) -> None:
        """Record a snapshot (not to be changed afterwards); returns at once."""
        self._put({"type": "snapshot", "time": snapshot["time"], "snapshot": snapshot})

    def event(self, kind: str, data: Any = None, *, at: float | None = None) -> None:
        """Record an event of ``kind`` (a RunEvent kind or one of :data:`EVENT_KINDS`)."""
        kind = _RENAMED.get(kind, kind)
        if kind not in EVENT_KINDS:
            raise ValueError(f"unknown event kind {kind!r} (known: {', '.join(EVENT_KINDS)})")
        when = round(time.time() if at is None else at, 3)
        self._put({"type": "event", "time": when, "kind": kind, "data": event_data(kind, data)})

    def _work(self) -> None:
        while True:
            line = self._queue.get()
            if line is None:
                break
            self._file.write(json.dumps(line, separators=(",", ":"), allow_nan=False) + "\n")
            self.lines += 1
            if self._queue.empty():
                self._file.flush()
        self._file.flush()

    def close(self) -> None:
        """Write what is queued, then close the file; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        self._thread.join(timeout=10.0)
        self._file.close()


@dataclass(frozen=True)
class Recording:
    """A recording read back: its header, snapshots and events (each line as written)."""

    path: Path
    header: dict[str, Any]
    snapshots: list[dict[str, Any]]
    events: list[dict[str, Any]]

    @property
    def duration(self) -> float:
        """Seconds from the first snapshot to the last."""
        if len(self.snapshots) < 2:
            return 0.0
        return float(self.snapshots[-1]["time"] - self.snapshots[0]["time"])

    def events_until(self, when: float) -> list[dict[str, Any]]:
        """The events recorded at or before ``when``."""
        return [event for event in self.events if event["time"] <= when]


def _lines(path: Path) -> Iterator[tuple[int, dict[str, Any]]]:
    try:
        handle = path.open(encoding="utf-8")
    except OSError as error:
        raise InputError(f"{path}: cannot read the recording: {error}") from error
    with handle:
        for number, text in enumerate(handle, start=1):
            if not text.strip():
                continue
            try:
                line = json.loads(text)
            except json.JSONDecodeError as error:
                raise InputError(f"{path}, line {number}: not JSON ({error.msg})") from error
            if not isinstance(line, dict) or "type" not in line:
                raise InputError(f"{path}, line {number}: a line must be an object with a type")
            yield number, line


def read_recording(path: Path) -> Recording:
    """Read a recording; InputError naming the line for anything malformed."""
    path = Path(path)
    header: dict[str, Any] | None = None
    snapshots: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    for number, line in _lines(path):
        kind = line["type"]
        if kind == "header":
            if line.get("format") != FORMAT:
                raise InputError(
                    f"{path}, line {number}: format {line.get('format')!r} is not {FORMAT!r}"
                )
            header = line
        elif kind == "snapshot":
            snapshot = line.get("snapshot")
            if not isinstance(snapshot, dict) or snapshot.get("schema") != SCHEMA:
                raise InputError(f"{path}, line {number}: not a {SCHEMA} snapshot")
            snapshots.append(snapshot)
        elif kind == "event":
            events.append(line)
        else:
            raise InputError(f"{path}, line {number}: unknown line type {kind!r}")
    if header is None:
        raise InputError(f"{path}: no header line (is this a macgyver recording?)")
    if not snapshots:
        raise InputError(f"{path}: the recording has no snapshot")
    return Recording(path=path, header=header, snapshots=snapshots, events=events)
