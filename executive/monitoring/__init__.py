"""Operator monitoring of a run: snapshots over zenoh, recording, controls, live views, replay.

The executive side, wired into a :class:`~executive.trees.run_loop.Run` by
:func:`attach_monitoring`::

    run = Run(root=root, devices=devices, action="squeegee", on_tick=..., on_event=...)
    with attach_monitoring(run, robot="sim", record=Path("runs/x.jsonl")) as monitor:
        report = run.execute()
        monitor.finish(report)

:class:`RunMonitor` chains itself after the run's own ``on_tick`` / ``on_event``
callbacks. After each tick it builds a snapshot only when the tick changed something
(or once a second), hands it to the publisher's thread and the recorder's thread, and
returns: the tick is never held up by zenoh or the disk. Events (attempts, faults,
pause/resume/abort, operator commands with their source) go to the recording.

Modules: :mod:`.snapshot` (what a snapshot holds; the JSON Schema beside it),
:mod:`.publisher` (zenoh publication, late-joiner queryable, liveliness; the monitor's
watcher), :mod:`.recorder` (JSONL), :mod:`.control` (pause/resume/abort queryable),
:mod:`.tui` and :mod:`.web` (views), :mod:`.replay` (a recording played back).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import py_trees
import zenoh

from executive.monitoring.control import ControlServer
from executive.monitoring.publisher import MONITOR_ENDPOINT, SnapshotPublisher
from executive.monitoring.recorder import Recorder
from executive.monitoring.snapshot import SnapshotBuilder, new_run_id, outcome_json
from executive.trees.run_loop import Run, RunEvent, RunReport

__all__ = ["MONITOR_ENDPOINT", "RunMonitor", "attach_monitoring", "open_monitoring_session"]

TickCallback = Callable[[py_trees.trees.BehaviourTree, float], None]
EventCallback = Callable[[RunEvent], None]


class RunMonitor:
    """Publishes and records one run's snapshots and events (see the module docstring).

    ``publisher`` and ``recorder`` are optional (either alone works); ``heartbeat`` is
    the longest time between two snapshots while the run ticks without changes.
    """

    def __init__(
        self,
        run: Run,
        *,
        robot: str,
        publisher: SnapshotPublisher | None = None,
        recorder: Recorder | None = None,
        run_id: str | None = None,
        heartbeat: float = 1.0,
    ) -> None:
        self.run = run
        self.publisher = publisher
        self.recorder = recorder
        self.heartbeat = heartbeat
        self.builder = SnapshotBuilder(
            run.tree, robot=robot, action=run.action, strategy=run.strategy, run_id=run_id
        )
        self.builder.attach_visitor()
        self.control: ControlServer | None = None
        self._owned_session: zenoh.Session | None = None
        self._signature: tuple[Any, ...] | None = None
        self._offered_at = 0.0
        self.snapshots = 0
        self._chained_tick: TickCallback | None = None
        self._chained_event: EventCallback | None = None

    @property
    def run_id(self) -> str:
        """The run's id (in every snapshot and the recording's header)."""
        return self.builder.run_id

    def chain(self) -> None:
        """Install this monitor's callbacks on the run, after the ones it already has."""
        self._chained_tick, self._chained_event = self.run.on_tick, self.run.on_event
        self.run.on_tick, self.run.on_event = self.on_tick, self.on_event

    def _state(self) -> str:
        return "paused" if self.run.paused and not self.run.aborted else "running"

    def on_tick(self, tree: py_trees.trees.BehaviourTree, seconds: float) -> None:
        """After every tick: count it; a snapshot if something changed or one is due."""
        if self._chained_tick is not None:
            self._chained_tick(tree, seconds)
        self.builder.ticks.add(seconds)
        state = self._state()
        signature = self.builder.signature(state)
        now = time.monotonic()
        if signature != self._signature or now - self._offered_at >= self.heartbeat:
            self._signature = signature
            self.emit(state=state)

    def on_event(self, event: RunEvent) -> None:
        """A run event: recorded; pause and resume also change the snapshot's state."""
        if self._chained_event is not None:
            self._chained_event(event)
        if self.recorder is not None:
            self.recorder.event(event.kind, event.data, at=event.time)
        if event.kind in ("paused", "resumed"):
            self.emit(state="paused" if event.kind == "paused" else "running")

    def record_command(self, command: dict[str, Any]) -> None:
        """An operator command (from the control queryable), with its source."""
        if self.recorder is not None:
            self.recorder.event("operator_command", command)

    def emit(self, *, state: str, outcome: dict[str, Any] | None = None) -> dict[str, Any]:
        """Build a snapshot now and hand it to the publisher and the recorder."""
        snapshot = self.builder.build(state=state, outcome=outcome)
        self._offered_at = time.monotonic()
        self.snapshots += 1
        if self.publisher is not None:
            self.publisher.offer(snapshot)
        if self.recorder is not None:
            self.recorder.snapshot(snapshot)
        return snapshot

    def finish(self, report: RunReport) -> dict[str, Any]:
        """The final snapshot, with the run's outcome; the "run_ended" event."""
        outcome = outcome_json(report)
        snapshot = self.emit(state="ended", outcome=outcome)
        if self.recorder is not None:
            self.recorder.event("run_ended", {**outcome, "report": report.to_json()})
        if self.publisher is not None:
            self.publisher.flush()
        return snapshot

    def close(self) -> None:
        """Stop the controls, the publisher and the recorder; close an owned session."""
        if self.control is not None:
            self.control.close()
        if self.publisher is not None:
            self.publisher.close()
        if self.recorder is not None:
            self.recorder.close()
        if self._owned_session is not None and not self._owned_session.is_closed():
            self._owned_session.close()

    def __enter__(self) -> RunMonitor:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()


def open_monitoring_session(
    *,
    listen: Sequence[str] = (MONITOR_ENDPOINT,),
    connect: Sequence[str] = (),
    config_file: str | None = None,
    listen_flag: str = "--monitor-listen",
) -> zenoh.Session:
    """A zenoh session for monitoring only: listens where monitors connect by default.

    ``config_file``: a zenoh JSON5 file (TLS with client certificates, access control:
    docs/security.md); ``listen`` overrides its listeners when given, and is the default
    when neither says. A port in use is a ConfigError naming ``listen_flag``.
    """
    from drivers.zenoh_common.options import ZenohOptions
    from drivers.zenoh_common.session import open_session

    return open_session(
        ZenohOptions(
            listen=tuple(listen) if config_file is None else (),
            connect=tuple(connect),
            config_file=config_file,
            listen_flag=listen_flag,
            fallback_listen=tuple(listen),
        )
    )


def attach_monitoring(
    run: Run,
    *,
    robot: str,
    session: zenoh.Session | None = None,
    publish: bool = True,
    record: Path | None = None,
    control: bool = True,
    listen: Sequence[str] = (MONITOR_ENDPOINT,),
    run_id: str | None = None,
    heartbeat: float = 1.0,
) -> RunMonitor:
    """Monitor ``run``: snapshots on zenoh, controls, a recording; before ``run.execute()``.

    ``session``: the zenoh session to publish on (the caller's: it stays open); None
    opens a monitoring session listening on ``listen`` (closed with the monitor) before
    the recording is created, so that a port in use leaves no recording behind.
    ``publish=False`` needs no zenoh at all (recording only; no controls then).
    ``record``: the JSONL file to write (see
    :func:`~executive.monitoring.recorder.default_recording_path`), or None.
    """
    run_id = run_id or new_run_id()
    owned: zenoh.Session | None = None
    if publish and session is None:
        session = owned = open_monitoring_session(listen=listen)
    recorder = None
    if record is not None:
        recorder = Recorder(
            record, run_id=run_id, robot=robot, action=run.action, started_at=time.time()
        )
    publisher = None
    if publish:
        assert session is not None
        publisher = SnapshotPublisher(session, robot=robot, heartbeat=heartbeat)
    monitor = RunMonitor(
        run,
        robot=robot,
        publisher=publisher,
        recorder=recorder,
        run_id=run_id,
        heartbeat=heartbeat,
    )
    monitor._owned_session = owned
    if publish and control and session is not None:
        monitor.control = ControlServer(
            session, robot=robot, run=run, run_id=run_id, on_command=monitor.record_command
        )
    monitor.chain()
    return monitor
