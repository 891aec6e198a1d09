"""A generic device node: serves any Arm, Scio or Camera over zenoh (docs/protocol.md).

:class:`DeviceNode` takes a device object implementing one of the driver Protocols
(the simulator's, a mock, a real driver) and serves it on ``macgyver/<robot>/<kind>``:

- one queryable on ``.../cmd/*``: each query is a command; long operations run as the
  device's own jobs, each watched on its own thread, and are answered when they end;
  the node enforces the request's ``timeout_s`` itself (cancelling the job, and for an
  arm calling ``stop()``) and answers "timeout";
- a publisher on ``.../state``: the device's state when it changes and at least once
  per ``heartbeat`` seconds;
- a liveliness token ``.../alive``, declared once everything else is ready and
  withdrawn first on close, so a client that sees it can send commands.

Calls into the device are serialised by one lock (the mock backends are not
thread-safe, and a real driver need not be). :class:`NodeFaults` injects protocol
faults for hardware-in-the-loop tests (a held reply, a reply to the wrong request).
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import zenoh

from drivers.arm.protocol import Arm
from drivers.camera.protocol import Camera
from drivers.errors import DeviceTimeout
from drivers.jobs import Job
from drivers.scio.protocol import Scio
from drivers.zenoh_common.codec import (
    SCHEMA,
    BulkArray,
    DeviceKeys,
    ErrorReply,
    ProtocolError,
    Reply,
    Request,
    WireError,
    arm_state_to_wire,
    attach_points_from_wire,
    decode_message,
    decode_request,
    encode_error,
    encode_message,
    encode_reply,
    error_to_wire,
    frame_to_wire,
    object_ref_from_wire,
    outcome_to_wire,
    reading_to_wire,
    scio_status_to_wire,
)
from scorers.errors import ConfigError

_log = logging.getLogger(__name__)

Encoded = tuple[dict[str, Any], dict[str, BulkArray]]
_MAX_POLL = 0.01
_KEEP = 1000
_BULK_ENCODING = zenoh.Encoding.APPLICATION_OCTET_STREAM.with_schema("macgyver-bulk/1")


def _nothing(_value: Any) -> Encoded:
    return {}, {}


@dataclass(frozen=True)
class Operation:
    """One command a node serves: ``run(device, request)`` and how its value travels.

    With ``job=True`` ``run`` returns a Job whose result ``encode`` turns into the
    reply; otherwise ``run``'s return value is encoded at once (state, stop, status).
    """

    run: Callable[[Any, Request], Any]
    encode: Callable[[Any], Encoded] = _nothing
    job: bool = True


def _arg(request: Request, key: str) -> Any:
    if key not in request.args:
        raise ProtocolError(f"{request.operation}: argument {key!r} is missing")
    return request.args[key]


def _text_arg(request: Request, key: str) -> str:
    value = _arg(request, key)
    if not isinstance(value, str) or not value:
        raise ProtocolError(f"{request.operation}: argument {key!r} must be a name, got {value!r}")
    return value


def _tool_arg(request: Request) -> tuple[str, ...]:
    tool = _arg(request, "tool")
    if not isinstance(tool, list) or not tool or not all(isinstance(t, str) for t in tool):
        raise ProtocolError(f"execute_action: 'tool' must be a list of names, got {tool!r}")
    return tuple(tool)


def _ref(request: Request, slot: str) -> Any:
    return object_ref_from_wire(_arg(request, slot), request.arrays, slot=slot)


def _stop(arm: Arm, _request: Request) -> None:
    arm.stop()


ARM_OPERATIONS: dict[str, Operation] = {
    "state": Operation(lambda arm, _r: arm.state(), lambda s: (arm_state_to_wire(s), {}), False),
    "stop": Operation(_stop, job=False),
    "move_home": Operation(lambda arm, _r: arm.move_home()),
    "pick": Operation(lambda arm, r: arm.pick(target=_ref(r, "target"))),
    "attach": Operation(
        lambda arm, r: arm.attach(
            part=_ref(r, "part"),
            handle=_ref(r, "handle"),
            attachment=_text_arg(r, "attachment"),
            points=attach_points_from_wire(r.args.get("points", [])),
        )
    ),
    "execute_action": Operation(
        lambda arm, r: arm.execute_action(action=_text_arg(r, "action"), tool=_tool_arg(r)),
        lambda outcome: (outcome_to_wire(outcome), {}),
    ),
    "release": Operation(lambda arm, _r: arm.release()),
    "reset_workspace": Operation(lambda arm, _r: arm.reset_workspace()),
}

SCIO_OPERATIONS: dict[str, Operation] = {
    "status": Operation(
        lambda scio, _r: scio.status(), lambda s: (scio_status_to_wire(s), {}), False
    ),
    "white_reference": Operation(lambda scio, _r: scio.white_reference()),
    "scan": Operation(lambda scio, r: scio.scan(target=_ref(r, "target")), reading_to_wire),
}

CAMERA_OPERATIONS: dict[str, Operation] = {
    "capture": Operation(lambda camera, _r: camera.capture(), frame_to_wire),
}

OPERATIONS: dict[str, dict[str, Operation]] = {
    "arm": ARM_OPERATIONS,
    "scio": SCIO_OPERATIONS,
    "camera": CAMERA_OPERATIONS,
}


def device_kind(device: Any) -> str:
    """ "arm", "scio" or "camera": the Protocol ``device`` implements."""
    for kind, protocol in (("arm", Arm), ("scio", Scio), ("camera", Camera)):
        if isinstance(device, protocol):
            return kind
    raise ConfigError(
        f"{type(device).__name__} implements none of the Arm, Scio or Camera protocols; "
        "a device node cannot serve it"
    )


def device_state(kind: str, device: Any, *, connected: bool) -> dict[str, Any]:
    """The state a node publishes for ``device``."""
    if kind == "arm":
        return arm_state_to_wire(device.state())
    if kind == "scio":
        return scio_status_to_wire(device.status())
    return {"connected": connected}


@dataclass
class NodeFaults:
    """Protocol faults a test injects into a node.

    ``hold_reply``: operation -> seconds the finished answer is held back before it is
    sent (``math.inf``: never sent; the query stays open until the node closes).
    ``wrong_request_id``: operations whose answer names another request.
    """

    hold_reply: dict[str, float] = field(default_factory=dict)
    wrong_request_id: set[str] = field(default_factory=set)


@dataclass
class _Active:
    request: Request
    job: Job[Any]


class DeviceNode:
    """Serves one device on ``macgyver/<robot>/<kind>``; :meth:`start`, then :meth:`close`.

    ``session`` is the caller's (the node never closes it). ``close_device``: close the
    device when the node closes. ``state_period`` is how often the state is sampled,
    ``heartbeat`` the longest gap between two state messages, ``poll`` how often a
    running job is first looked at (the interval doubles up to 10 ms for a long one).
    ``lock`` serialises calls into the device; nodes whose devices share one world (the
    simulator's arm, camera and SCiO) share one lock.
    """

    def __init__(
        self,
        session: zenoh.Session,
        device: Any,
        *,
        robot: str = "sim",
        kind: str | None = None,
        close_device: bool = True,
        state_period: float = 0.05,
        heartbeat: float = 1.0,
        poll: float = 0.001,
        faults: NodeFaults | None = None,
        lock: threading.RLock | None = None,
    ) -> None:
        self.session = session
        self.device = device
        self.kind = kind or device_kind(device)
        if self.kind not in OPERATIONS:
            raise ConfigError(f"device kind {self.kind!r} is not one of {', '.join(OPERATIONS)}")
        self.keys = DeviceKeys(robot=robot, device=self.kind)
        self.operations = OPERATIONS[self.kind]
        self.close_device = close_device
        self.state_period = state_period
        self.heartbeat = heartbeat
        self.poll = poll
        self.faults = faults or NodeFaults()
        self._device_lock = lock or threading.RLock()
        self._closing = threading.Event()
        self._active: dict[str, _Active] = {}
        self._active_lock = threading.Lock()
        self._threads: set[threading.Thread] = set()
        self._token: zenoh.LivelinessToken | None = None
        self._queryable: Any = None
        self._publisher: zenoh.Publisher | None = None
        self._state_thread: threading.Thread | None = None
        self._last_state: dict[str, Any] | None = None
        self._last_published = 0.0
        # The latest requests and answers, for tests and logs.
        self.requests: deque[Request] = deque(maxlen=_KEEP)
        # (operation, request id, monotonic time) of each answer sent.
        self.replies_sent: deque[tuple[str, str, float]] = deque(maxlen=_KEEP)
        self.started = False

    @property
    def name(self) -> str:
        """The served device's name."""
        return str(getattr(self.device, "name", self.kind))

    def __enter__(self) -> DeviceNode:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- lifecycle -------------------------------------------------------------------------

    def start(self) -> DeviceNode:
        """Connect the device, declare the queryable and publisher, then the token."""
        self.device.connect()
        self._publisher = self.session.declare_publisher(
            self.keys.state,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self._queryable = self.session.declare_queryable(
            self.keys.commands, zenoh.handlers.Callback(self._on_query)
        )
        self._publish_state(force=True)
        self._state_thread = threading.Thread(
            target=self._state_loop, name=f"{self.keys.prefix} state", daemon=True
        )
        self._state_thread.start()
        self._token = self.session.liveliness().declare_token(self.keys.alive)
        self.started = True
        _log.info("serving %s (%s) on %s", self.name, self.kind, self.keys.prefix)
        return self

    def close(self) -> None:
        """Withdraw the token first, then stop serving; cancel running jobs. Idempotent."""
        if self._closing.is_set():
            return
        self._closing.set()
        for entity in (self._token, self._queryable, self._publisher):
            if entity is None:
                continue
            # A ZError: the session was closed under the node (a simulated crash).
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        if self._state_thread is not None:
            self._state_thread.join(timeout=2.0)
        for thread in list(self._threads):
            thread.join(timeout=1.0)
        with self._active_lock:
            active = list(self._active.values())
        with self._device_lock:
            for entry in active:
                entry.job.cancel()
            if self.close_device:
                self.device.close()

    # -- state -----------------------------------------------------------------------------

    def _state_loop(self) -> None:
        while not self._closing.wait(self.state_period):
            try:
                self._publish_state()
            except Exception as error:  # a state read must not kill the node
                _log.warning("%s: cannot publish state: %s", self.keys.prefix, error)

    def _publish_state(self, *, force: bool = False) -> None:
        with self._device_lock:
            state = device_state(self.kind, self.device, connected=not self._closing.is_set())
        now = time.monotonic()
        due = now - self._last_published >= self.heartbeat
        if not (force or due or state != self._last_state) or self._publisher is None:
            return
        self._last_state, self._last_published = state, now
        envelope = {
            "schema": SCHEMA,
            "kind": "state",
            "device": self.kind,
            "name": self.name,
            "time": time.time(),
            "state": state,
        }
        with contextlib.suppress(zenoh.ZError):  # closing
            self._publisher.put(encode_message(envelope))

    # -- commands --------------------------------------------------------------------------

    def _on_query(self, query: zenoh.Query) -> None:
        # Never block zenoh's callback: every query gets its own thread.
        thread = threading.Thread(
            target=self._serve, args=(query,), name=f"{self.keys.prefix} {query.key_expr}"
        )
        thread.daemon = True
        self._threads.add(thread)
        thread.start()

    def _serve(self, query: zenoh.Query) -> None:
        if self._closing.is_set():  # no answer from a node that is going away
            query.drop()
            return
        try:
            answer = self._answer(query)
            if answer is not None:
                self._send(query, answer)
        except Exception as error:  # the node must survive anything one request does
            _log.exception("%s: request failed: %s", self.keys.prefix, error)
        finally:
            with contextlib.suppress(Exception):
                query.drop()
            self._threads.discard(threading.current_thread())

    def _answer(self, query: zenoh.Query) -> Reply | ErrorReply | None:
        operation = str(query.key_expr).rsplit("/", 1)[-1]
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            request = decode_request(payload)
        except ProtocolError as error:
            return _error_reply(_request_id_of(payload), operation, "bad_request", str(error))
        self.requests.append(request)
        if request.operation != operation:
            detail = f"request names {request.operation!r} but was sent to {query.key_expr}"
            return _error_reply(request.request_id, operation, "bad_request", detail)
        if operation == "describe":
            return Reply(request.request_id, operation, self.describe())
        if operation == "cancel":
            return Reply(request.request_id, operation, {"cancelled": self._cancel(request)})
        spec = self.operations.get(operation)
        if spec is None:
            known = ", ".join(sorted({*self.operations, "describe", "cancel"}))
            detail = f"the {self.kind} node has no operation {operation!r} (it has {known})"
            return _error_reply(request.request_id, operation, "unknown_operation", detail)
        try:
            with self._device_lock:
                value = spec.run(self.device, request)
            if spec.job:
                value = self._finish(request, value)
            result, arrays = spec.encode(value)
        except ProtocolError as error:
            return _error_reply(request.request_id, operation, "bad_request", str(error))
        except _Abandoned:
            return None
        except Exception as error:  # typed device errors and anything unexpected
            return ErrorReply(request.request_id, operation, error_to_wire(error))
        finally:
            if spec.job and not self._closing.is_set():
                # The state changed with the operation: publish it before the answer.
                self._publish_state(force=True)
        return Reply(request.request_id, operation, result, arrays)

    def _finish(self, request: Request, job: Job[Any]) -> Any:
        """Wait for ``job`` (enforcing the request's timeout) and return its result."""
        started = time.monotonic()
        deadline = None if request.timeout_s is None else started + request.timeout_s
        poll = self.poll
        with self._active_lock:
            self._active[request.request_id] = _Active(request=request, job=job)
        try:
            while True:
                with self._device_lock:
                    if job.done():
                        return job.result()
                if self._closing.is_set():
                    with self._device_lock:
                        job.cancel()
                    raise _Abandoned
                if deadline is not None and time.monotonic() >= deadline:
                    self._give_up(job)
                    raise DeviceTimeout(
                        device=self.name,
                        operation=request.operation,
                        seconds=float(request.timeout_s or 0.0),
                        hint="the device node cancelled it",
                    )
                self._closing.wait(poll)
                poll = min(2 * poll, _MAX_POLL)
        finally:
            with self._active_lock:
                self._active.pop(request.request_id, None)

    def _give_up(self, job: Job[Any]) -> None:
        with self._device_lock:
            job.cancel()
            if self.kind == "arm":
                # A motion past its deadline is not left running: stop the arm.
                self.device.stop()

    def _cancel(self, request: Request) -> bool:
        target = request.args.get("request_id")
        with self._active_lock:
            entry = self._active.get(target) if isinstance(target, str) else None
        if entry is None:
            return False
        with self._device_lock:
            return bool(entry.job.cancel())

    def _send(self, query: zenoh.Query, answer: Reply | ErrorReply) -> None:
        hold = self.faults.hold_reply.get(answer.operation, 0.0)
        if hold > 0:
            self._closing.wait(None if math.isinf(hold) else hold)
            if self._closing.is_set():
                return
        if answer.operation in self.faults.wrong_request_id:
            answer = _with_request_id(answer, "0" * 32)
        try:
            if isinstance(answer, ErrorReply):
                query.reply_err(encode_error(answer), encoding=zenoh.Encoding.APPLICATION_JSON)
            else:
                payload = encode_reply(answer)
                encoding = _BULK_ENCODING if answer.arrays else zenoh.Encoding.APPLICATION_JSON
                query.reply(query.key_expr, payload, encoding=encoding)
            self.replies_sent.append((answer.operation, answer.request_id, time.monotonic()))
        except zenoh.ZError as error:  # the querier gave up or the session closed
            _log.info("%s: reply to %s not sent: %s", self.keys.prefix, answer.operation, error)

    def describe(self) -> dict[str, Any]:
        """What ``describe`` answers: kind, name, operations, schema."""
        return {
            "kind": self.kind,
            "name": self.name,
            "schema": SCHEMA,
            "operations": sorted({*self.operations, "describe", "cancel"}),
        }


class _Abandoned(Exception):
    """The node closed while a job ran: the query is dropped without an answer."""


def _error_reply(request_id: str, operation: str, code: str, message: str) -> ErrorReply:
    return ErrorReply(request_id, operation, WireError(code, message, {"detail": message}))


def _with_request_id(answer: Reply | ErrorReply, request_id: str) -> Reply | ErrorReply:
    if isinstance(answer, ErrorReply):
        return ErrorReply(request_id, answer.operation, answer.error)
    return Reply(request_id, answer.operation, answer.result, answer.arrays)


def _request_id_of(payload: bytes) -> str:
    """The request id of a message the node cannot read, if it can find one."""
    try:
        envelope, _ = decode_message(payload)
    except ProtocolError:
        return "unknown"
    value = envelope.get("request_id")
    return value if isinstance(value, str) and value else "unknown"


def serve(
    session: zenoh.Session,
    devices: Iterable[Any] | Mapping[str, Any],
    *,
    robot: str = "sim",
    faults: Mapping[str, NodeFaults] | None = None,
) -> list[DeviceNode]:
    """Start one node per device (a mapping gives each its kind); close them all on failure.

    The nodes share one lock: devices served together may share one world.
    """
    items = devices.items() if isinstance(devices, Mapping) else [(None, d) for d in devices]
    lock = threading.RLock()
    nodes: list[DeviceNode] = []
    try:
        for kind, device in items:
            node = DeviceNode(
                session,
                device,
                robot=robot,
                kind=kind,
                faults=(faults or {}).get(kind or device_kind(device)),
                lock=lock,
            )
            nodes.append(node.start())
    except BaseException:
        for node in reversed(nodes):
            node.close()
        raise
    return nodes
