"""Operator controls: pause, resume and abort a run through a zenoh queryable on the executive.

A control is a query on ``macgyver/<robot>/executive/control`` whose payload is
``{"command": "pause" | "resume" | "abort", "source": "who asks"}``. The executive
answers at once with ``{"ok": true, "command", "state", "run_id", "message"}`` (the
state the run is in, or goes to at its next tick), or with an error reply
``{"ok": false, "error"}`` for a command it does not know. Each control is recorded
with its source (the ``on_command`` callback: the recorder's "operator_command").

- pause: :meth:`Run.pause` — the tree is not ticked from the next tick on;
- resume: :meth:`Run.resume`;
- abort: :meth:`Run.abort` — the run's safe stop (arm stopped, tree preempted), then it
  ends (exit code 130).
"""

from __future__ import annotations

import contextlib
import getpass
import json
import os
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from drivers.errors import DeviceUnavailable
from executive.monitoring.publisher import control_key, executive_keys
from executive.trees.run_loop import Run

COMMANDS = ("pause", "resume", "abort")


def default_source() -> str:
    """Who is asking, for the record: "user@host pid N"."""
    try:
        user = getpass.getuser()
    except (KeyError, OSError):
        user = "unknown"
    return f"{user}@{socket.gethostname()} pid {os.getpid()}"


class ControlServer:
    """Serves the controls of one run (see the module docstring); :meth:`close` ends it."""

    def __init__(
        self,
        session: zenoh.Session,
        *,
        robot: str,
        run: Run,
        run_id: str,
        on_command: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.robot = robot
        self.run = run
        self.run_id = run_id
        self.key = control_key(robot)
        self._on_command = on_command
        self._lock = threading.Lock()
        self.received: list[dict[str, Any]] = []
        self._queryable = session.declare_queryable(
            self.key, zenoh.handlers.Callback(self._on_query)
        )

    def _state(self) -> str:
        if self.run.aborted:
            return "aborting"
        return "paused" if self.run.paused else "running"

    def handle(self, command: str, source: str) -> dict[str, Any]:
        """Carry out ``command`` for ``source``; the answer (ValueError if unknown)."""
        if command not in COMMANDS:
            raise ValueError(f"unknown control {command!r} (known: {', '.join(COMMANDS)})")
        with self._lock:
            if command == "abort":
                self.run.abort(reason=f"operator abort from {source}")
                message = "aborting: the arm is stopped and the run ends"
            elif self.run.aborted:
                message = f"the run is aborting; {command} ignored"
            elif command == "pause":
                self.run.pause(reason=f"operator pause from {source}")
                message = "paused: the tree is held from the next tick"
            else:
                self.run.resume(reason=f"operator resume from {source}")
                message = "resumed"
            answer = {
                "ok": True,
                "command": command,
                "state": self._state(),
                "run_id": self.run_id,
                "message": message,
            }
            record = {"command": command, "source": source, "state": answer["state"]}
            self.received.append(record)
        if self._on_command is not None:
            self._on_command(record)
        return answer

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            request = json.loads(query.payload.to_bytes().decode()) if query.payload else {}
            if not isinstance(request, dict):
                raise ValueError("a control is a JSON object")
            command = str(request.get("command", ""))
            source = str(request.get("source") or "unknown")
            answer = self.handle(command, source)
        except (ValueError, UnicodeDecodeError) as error:
            with contextlib.suppress(zenoh.ZError):
                query.reply_err(json.dumps({"ok": False, "error": str(error)}).encode())
            return
        with contextlib.suppress(zenoh.ZError):
            query.reply(self.key, json.dumps(answer).encode())

    def close(self) -> None:
        """Stop serving; idempotent."""
        with contextlib.suppress(zenoh.ZError):
            self._queryable.undeclare()


def wait_for_executive(session: zenoh.Session, *, robot: str, timeout: float) -> bool:
    """Block until the executive's liveliness token is seen; True if it was."""
    seen = threading.Event()

    def on_token(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.set()

    subscriber = session.liveliness().declare_subscriber(
        executive_keys(robot).alive, zenoh.handlers.Callback(on_token), history=True
    )
    try:
        return seen.wait(timeout)
    finally:
        with contextlib.suppress(zenoh.ZError):
            subscriber.undeclare()


def send_control(
    session: zenoh.Session,
    *,
    robot: str,
    command: str,
    source: str | None = None,
    timeout: float = 3.0,
) -> dict[str, Any]:
    """Send a control and wait for the executive's answer.

    DeviceUnavailable when no executive answers (none holds the liveliness token, or
    it did not answer in ``timeout``); ValueError when it refused the control.
    """
    if command not in COMMANDS:
        raise ValueError(f"unknown control {command!r} (known: {', '.join(COMMANDS)})")
    payload = json.dumps({"command": command, "source": source or default_source()}).encode()
    key = control_key(robot)
    # A fresh session learns of the executive's queryable shortly after it connects: wait
    # for its token (declared after the queryable) before asking.
    started = time.monotonic()
    if not wait_for_executive(session, robot=robot, timeout=timeout):
        raise DeviceUnavailable(
            device="executive",
            operation=command,
            detail=f"no executive holds {executive_keys(robot).alive} (waited {timeout:.1f} s; "
            f"is `executive run` running with --robot {robot}, and do --connect/--listen "
            "reach it?)",
        )
    remaining = max(0.5, timeout - (time.monotonic() - started))
    replies = session.get(key, payload=payload, timeout=remaining)
    for reply in replies:
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes().decode())
        text = reply.err.payload.to_bytes().decode(errors="replace")  # type: ignore[union-attr]
        if text == "Timeout":  # zenoh's own answer: nobody replied in time
            break
        try:
            message = json.loads(text).get("error", text)
        except (json.JSONDecodeError, AttributeError):
            message = text  # zenoh's own error (e.g. "Timeout")
        raise ValueError(f"the executive refused the control: {message}")
    raise DeviceUnavailable(
        device="executive",
        operation=command,
        detail=f"no executive answered on {key} within {timeout:.1f} s (is `executive run` "
        f"running with --robot {robot}, and do --connect/--listen reach it? its token is "
        f"{executive_keys(robot).alive})",
    )
