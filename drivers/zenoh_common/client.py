"""What every zenoh client backend shares: its settings, the link to its node, timeouts,
the last state.

:func:`client_arguments` turns a backend's settings into the constructor arguments every
client takes (opening or reusing the run's shared session). :class:`ZenohClient` holds
the :class:`~drivers.zenoh_common.link.DeviceLink`, the per-operation timeouts, and (for
devices that publish one) the state the node last published; ``connect`` waits for the
node's liveliness token and, where there is a state, reads it once so it is known
before the first publication arrives.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from typing import Any, ClassVar

import zenoh

from drivers.registry import SharedResources, check_settings
from drivers.zenoh_common.codec import DeviceKeys, Request
from drivers.zenoh_common.link import DeviceLink, RemoteJob
from drivers.zenoh_common.options import CONNECTION_SETTINGS
from drivers.zenoh_common.session import client_session
from scorers.errors import ConfigError

#: Timeout of the quick queries (state, status, stop, cancel), in seconds.
QUICK_TIMEOUT = 2.0
#: Seconds a client waits for an answer past a request's own timeout (``reply_margin``).
DEFAULT_REPLY_MARGIN = 0.5


#: Settings every zenoh client backend takes, beside the connection settings.
CLIENT_SETTINGS = ("robot", "name", "timeouts", "connect_timeout", "reply_margin")


def client_arguments(
    kind: str,
    settings: Mapping[str, Any],
    shared: SharedResources,
    *,
    defaults: Mapping[str, float],
    extra: tuple[str, ...] = (),
) -> tuple[dict[str, Any], dict[str, Any]]:
    """A zenoh backend factory's common constructor arguments, and the checked settings.

    Checks ``settings`` (connection settings, :data:`CLIENT_SETTINGS` and ``extra``),
    opens or reuses the shared session, and returns the keyword arguments every client
    takes (session, robot, name, timeouts, connect_timeout, reply_margin).
    """
    checked = check_settings(
        kind, "zenoh", settings, allowed=(*CONNECTION_SETTINGS, *CLIENT_SETTINGS, *extra)
    )
    session, robot = client_session(kind, checked, shared)
    arguments = {
        "session": session,
        "robot": robot,
        "name": str(checked.get("name", kind)),
        "timeouts": parse_timeouts(kind, checked.get("timeouts"), defaults),
        "connect_timeout": float(checked.get("connect_timeout", 10.0)),
        "reply_margin": float(checked.get("reply_margin", DEFAULT_REPLY_MARGIN)),
    }
    return arguments, checked


def parse_timeouts(kind: str, value: Any, defaults: Mapping[str, float]) -> dict[str, float]:
    """Per-operation timeouts: ``defaults`` updated by ``value`` (operation -> seconds > 0)."""
    where = f"[{kind}] backend 'zenoh': timeouts"
    if value is None:
        return dict(defaults)
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where} must be a table of operation = seconds, got {value!r}")
    timeouts = dict(defaults)
    for operation, seconds in value.items():
        if operation not in defaults:
            raise ConfigError(
                f"{where}: unknown operation {operation!r} (known: {', '.join(sorted(defaults))})"
            )
        if not isinstance(seconds, int | float) or isinstance(seconds, bool) or not seconds > 0:
            raise ConfigError(f"{where}: {operation} must be a positive number, got {seconds!r}")
        timeouts[operation] = float(seconds)
    return timeouts


class ZenohClient:
    """Base of the zenoh backends; subclasses set the class attributes below."""

    #: The device kind in keys and messages ("arm", "scio", "camera").
    kind: ClassVar[str] = "device"
    #: Per-operation timeouts in seconds, updated by the ``timeouts`` setting.
    default_timeouts: ClassVar[Mapping[str, float]] = {}
    #: The query that returns the device's state on connect, or None for no state.
    state_operation: ClassVar[str | None] = None

    def __init__(
        self,
        session: zenoh.Session,
        *,
        robot: str = "sim",
        name: str | None = None,
        timeouts: Mapping[str, float] | None = None,
        connect_timeout: float = 10.0,
        reply_margin: float = 0.5,
    ) -> None:
        self._name = name or self.kind
        self.timeouts = {**self.default_timeouts, **dict(timeouts or {})}
        self.connect_timeout = connect_timeout
        self._state_lock = threading.Lock()
        self._state: Any = self.initial_state()
        self.link = DeviceLink(
            session,
            DeviceKeys(robot=robot, device=self.kind),
            name=self._name,
            reply_margin=reply_margin,
            on_state=self._on_state if self.state_operation else None,
        )

    @property
    def name(self) -> str:
        """The device's name in messages."""
        return self._name

    def initial_state(self) -> Any:
        """The state before the node has said anything (None: no state)."""
        return None

    def decode_state(self, body: dict[str, Any]) -> Any:
        """The state from a published or queried body; ValueError if it is malformed."""
        raise NotImplementedError

    def _on_state(self, body: dict[str, Any]) -> None:
        try:
            state = self.decode_state(body)
        except ValueError:
            return  # a malformed publication is ignored; the last good state stands
        with self._state_lock:
            self._state = state

    def last_state(self) -> Any:
        """The state the node last published (or answered on connect)."""
        with self._state_lock:
            return self._state

    def connect(self) -> None:
        """Wait for the node (up to ``connect_timeout``) and read its state; idempotent."""
        self.link.connect(kind=self.kind, timeout=self.connect_timeout)
        if self.state_operation:
            reply = self.link.call(Request(operation=self.state_operation), timeout=QUICK_TIMEOUT)
            self._on_state(dict(reply.result))

    def _send_cancel(self, job: RemoteJob[Any]) -> None:
        """Ask the node to cancel a running request (a job's on_cancel hook)."""
        self.link.send(
            Request(
                operation="cancel",
                timeout_s=QUICK_TIMEOUT,
                args={"request_id": job.request.request_id},
            )
        )

    def close(self) -> None:
        """Stop following the node (the shared session stays open); idempotent."""
        self.link.close()
