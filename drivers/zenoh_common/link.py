"""A client's link to one device node (docs/protocol.md): :class:`DeviceLink` and the
job handles it answers, :class:`RemoteJob`.

:class:`DeviceLink` is the client side of the protocol for one device: it follows the
node's liveliness token, keeps the latest published state, and sends commands as
queries whose answers arrive in a :class:`RemoteJob` (a job handle that never blocks:
the zenoh callbacks complete it). A job fails promptly with DeviceUnavailable when the
node's token goes away mid-operation, with DeviceTimeout when no answer comes in time,
and with the typed error of an error reply.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from drivers.errors import DeviceError, DeviceTimeout, DeviceUnavailable, JobCancelled, JobNotDone
from drivers.zenoh_common.codec import (
    DeviceKeys,
    ErrorReply,
    ProtocolError,
    Reply,
    Request,
    decode_message,
    decode_reply,
    encode_request,
    error_from_wire,
)
from scorers.errors import ConfigError, MacgyverError

T = TypeVar("T")
_log = logging.getLogger(__name__)

# What zenoh itself answers (as an error reply) when a query's timeout passes.
_ZENOH_TIMEOUT = b"Timeout"
# The query timeout of a request without one (a day: zenoh needs a finite number).
_NO_TIMEOUT = 86_400.0

Decoder = Callable[[Reply], T]


class RemoteJob(Generic[T]):
    """A job answered by a device node: done once its reply (or its failure) arrived.

    It holds no thread: zenoh's reply callback, the link's liveliness callback or the
    deadline (checked in :meth:`done`) completes it. The first outcome wins; anything
    arriving later is discarded.
    """

    def __init__(
        self,
        link: DeviceLink,
        request: Request,
        *,
        description: str,
        decode: Decoder[T],
        deadline: float | None,
        on_cancel: Callable[[RemoteJob[Any]], None] | None = None,
    ) -> None:
        self._link = link
        self.request = request
        self._description = description
        self._decode = decode
        self._deadline = deadline
        self._on_cancel = on_cancel
        self._lock = threading.Lock()
        self._finished = threading.Event()
        self._cancelled = False
        self._value: T | None = None
        self._error: BaseException | None = None
        self._foreign_reply: str | None = None
        # What was asked, for error messages: "pick stick" rather than "pick".
        self.what = description.removeprefix(f"{link.name}: ") or request.operation
        self.started = time.monotonic()
        self.replied_at: float | None = None

    @property
    def description(self) -> str:
        """What the job does."""
        return self._description

    def _settle(self, *, value: Any = None, error: BaseException | None = None) -> bool:
        with self._lock:
            if self._finished.is_set():
                return False
            self._value, self._error = value, error
            self.replied_at = time.monotonic()
            self._finished.set()
        self._link._forget(self)
        return True

    def fail(self, error: BaseException) -> bool:
        """End the job with ``error`` unless it already ended; True if this ended it."""
        return self._settle(error=error)

    def on_reply(self, reply: zenoh.Reply) -> None:
        """Zenoh's reply callback: decode, check the request id, settle."""
        if self._finished.is_set():
            return
        link, operation = self._link, self.what
        try:
            if reply.ok is not None:
                payload = reply.ok.payload.to_bytes()
            else:
                payload = reply.err.payload.to_bytes()  # type: ignore[union-attr]
                if payload == _ZENOH_TIMEOUT:  # zenoh's own answer when its query timed out
                    self._fail_silent()
                    return
            answer = decode_reply(payload)
        except ProtocolError as error:
            self.fail(link.protocol_error(operation, error))
            return
        if answer.request_id != self.request.request_id:
            # Never taken for this request's answer; the deadline still applies.
            self._foreign_reply = answer.request_id
            _log.warning(
                "%s: discarded a reply to request %s while waiting for %s",
                link.name,
                answer.request_id,
                self.request.request_id,
            )
            return
        if isinstance(answer, ErrorReply):
            self.fail(error_from_wire(answer.error, device=link.name, operation=operation))
            return
        try:
            value = self._decode(answer)
        except ProtocolError as error:
            self.fail(link.protocol_error(operation, error))
        except MacgyverError as error:  # e.g. ScanFailed for a NaN spectrum
            self.fail(error)
        except Exception as error:  # an answer that decodes into nonsense
            self.fail(link.protocol_error(operation, f"{type(error).__name__}: {error}"))
        else:
            self._settle(value=value)

    def on_query_end(self) -> None:
        """Zenoh's drop callback: the query ended; without a reply that is a failure."""
        if not self._finished.is_set():
            self._fail_silent()

    def _fail_silent(self) -> None:
        elapsed = time.monotonic() - self.started
        if self._deadline is not None and time.monotonic() >= self._deadline - 0.05:
            self.fail(self._link.timeout_error(self.request, elapsed, self.what))
        elif self._foreign_reply is not None:
            detail = (
                f"the device node answered request {self._foreign_reply} instead of "
                f"{self.request.request_id} and sent nothing else"
            )
            self.fail(self._link.protocol_error(self.what, detail))
        else:
            self.fail(
                self._link.unavailable_error(
                    self.what,
                    "the device node ended the request without an answer "
                    f"after {elapsed:.2f} s (it went away or restarted)",
                )
            )

    def done(self) -> bool:
        """True once answered, failed or cancelled; a passed deadline fails the job here."""
        if self._finished.is_set():
            return True
        if self._deadline is not None and time.monotonic() >= self._deadline:
            elapsed = time.monotonic() - self.started
            self.fail(self._link.timeout_error(self.request, elapsed, self.what))
        return self._finished.is_set()

    def result(self) -> T:
        """The decoded answer, or the job's error raised."""
        if self._cancelled:
            raise JobCancelled(description=self._description)
        if not self.done():
            raise JobNotDone(description=self._description)
        if self._error is not None:
            raise self._error
        return self._value  # type: ignore[return-value]

    def cancel(self) -> bool:
        """Stop waiting and tell the node (best effort); True if the job was still running."""
        if not self._settle(error=JobCancelled(description=self._description)):
            return False
        self._cancelled = True
        if self._on_cancel is not None:
            self._on_cancel(self)
        return True

    def cancelled(self) -> bool:
        """True once cancelled while running."""
        return self._cancelled

    def wait(self, timeout: float) -> bool:
        """Block until done or ``timeout`` (scripts, benchmarks, tests; never in a tick)."""
        end = time.monotonic() + timeout
        while not self.done():
            remaining = end - time.monotonic()
            if remaining <= 0:
                return False
            wake = remaining if self._deadline is None else self._deadline - time.monotonic()
            self._finished.wait(max(0.0, min(remaining, wake)) + 0.001)
        return True


class DeviceLink:
    """One client's view of one device node: liveliness, latest state, commands.

    ``name`` is the device's name in error messages; ``reply_margin`` is how much
    longer than a request's own timeout the client waits for the node's answer (the
    node enforces the timeout itself and answers "timeout"; the margin lets that
    answer arrive).
    """

    def __init__(
        self,
        session: zenoh.Session,
        keys: DeviceKeys,
        *,
        name: str,
        reply_margin: float = 0.5,
        on_state: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.session = session
        self.keys = keys
        self.name = name
        self.reply_margin = reply_margin
        self._on_state = on_state
        self._lock = threading.Lock()
        self._alive = threading.Event()
        self._pending: set[RemoteJob[Any]] = set()
        self.lost_count = 0
        self.stop_requests = 0
        self._closed = False
        self._liveliness = session.liveliness().declare_subscriber(
            keys.alive, zenoh.handlers.Callback(self._on_liveliness), history=True
        )
        self._state_subscriber = session.declare_subscriber(
            keys.state, zenoh.handlers.Callback(self._on_state_sample)
        )

    # -- liveliness and state --------------------------------------------------------------

    @property
    def alive(self) -> bool:
        """True while the node's liveliness token is seen."""
        return self._alive.is_set()

    def wait_alive(self, timeout: float) -> bool:
        """Block until the node's token is seen (connect only); True if it was."""
        return self._alive.wait(timeout)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._alive.set()
            return
        self._alive.clear()
        with self._lock:
            self.lost_count += 1
            pending = list(self._pending)
        for job in pending:
            job.fail(
                self.unavailable_error(
                    job.what,
                    f"the device node went away during the operation (liveliness token "
                    f"{self.keys.alive} lost after {time.monotonic() - job.started:.2f} s)",
                )
            )

    def _on_state_sample(self, sample: zenoh.Sample) -> None:
        if self._on_state is None:
            return
        try:
            envelope, _ = decode_message(sample.payload.to_bytes())
        except ProtocolError as error:
            _log.warning("%s: ignored a malformed state message: %s", self.name, error)
            return
        state = envelope.get("state")
        if isinstance(state, dict):
            self._on_state(state)

    # -- errors ----------------------------------------------------------------------------

    def unavailable_error(self, operation: str, detail: str) -> DeviceUnavailable:
        """DeviceUnavailable for ``operation`` with ``detail``."""
        return DeviceUnavailable(device=self.name, operation=operation, detail=detail)

    def timeout_error(self, request: Request, elapsed: float, what: str = "") -> DeviceTimeout:
        """DeviceTimeout for a request the node did not answer in time."""
        return DeviceTimeout(
            device=self.name,
            operation=what or request.operation,
            seconds=request.timeout_s if request.timeout_s is not None else elapsed,
            hint=f"the device node at {self.keys.prefix} did not answer in time; "
            "check that it is running and not stuck",
        )

    def protocol_error(self, operation: str, error: ProtocolError | str) -> DeviceError:
        """DeviceError for an answer that breaks the protocol."""
        return DeviceError(
            device=self.name, operation=operation, detail=str(error), code="protocol"
        )

    # -- commands --------------------------------------------------------------------------

    def request(
        self,
        request: Request,
        *,
        decode: Decoder[T],
        description: str,
        on_cancel: Callable[[RemoteJob[Any]], None] | None = None,
    ) -> RemoteJob[T]:
        """Send ``request``; the job completes with ``decode(reply)`` or a typed error."""
        timeout = request.timeout_s
        deadline = None if timeout is None else time.monotonic() + timeout + self.reply_margin
        job: RemoteJob[T] = RemoteJob(
            self,
            request,
            description=description,
            decode=decode,
            deadline=deadline,
            on_cancel=on_cancel,
        )
        if self._closed:
            job.fail(self.unavailable_error(request.operation, "the client was closed"))
            return job
        if not self.alive:
            job.fail(
                self.unavailable_error(
                    request.operation,
                    f"no device node holds {self.keys.alive} (is it running, and is the "
                    "zenoh endpoint right?)",
                )
            )
            return job
        with self._lock:
            self._pending.add(job)
        try:
            payload = encode_request(request)
            self.session.get(
                self.keys.command(request.operation),
                zenoh.handlers.Callback(job.on_reply, job.on_query_end),
                payload=payload,
                # zenoh's own default query timeout is 10 s: always give one.
                timeout=_NO_TIMEOUT if timeout is None else timeout + self.reply_margin,
                consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        except (zenoh.ZError, ProtocolError) as error:
            job.fail(self.unavailable_error(request.operation, f"cannot send the request: {error}"))
        return job

    def send(self, request: Request) -> None:
        """Send ``request`` and forget it (stop, cancel): never blocks, never raises."""
        if self._closed:
            return
        try:
            self.session.get(
                self.keys.command(request.operation),
                zenoh.handlers.Callback(lambda _reply: None),
                payload=encode_request(request),
                timeout=request.timeout_s or 2.0,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        except Exception as error:  # never raise from a safety path
            _log.warning("%s: could not send %s: %s", self.name, request.operation, error)

    def call(self, request: Request, *, timeout: float) -> Reply:
        """Send ``request`` and block for its reply (connect-time calls only)."""
        job = self.request(
            Request(
                operation=request.operation,
                request_id=request.request_id,
                timeout_s=timeout,
                args=request.args,
                arrays=request.arrays,
            ),
            decode=lambda reply: reply,
            description=f"{self.name}: {request.operation}",
        )
        job.wait(timeout + self.reply_margin + 1.0)
        return job.result()

    def connect(self, *, kind: str, timeout: float) -> dict[str, Any]:
        """Wait for the node's token, then check it serves ``kind``; its ``describe`` answer."""
        if not self.wait_alive(timeout):
            raise self.unavailable_error(
                "connect",
                f"no device node held {self.keys.alive} within {timeout:.1f} s (start the "
                "node, and check --connect/--listen and --robot)",
            )
        reply = self.call(Request(operation="describe"), timeout=min(timeout, 5.0))
        served = reply.result.get("kind")
        if served != kind:
            raise ConfigError(
                f"{self.name}: the node at {self.keys.prefix} serves a {served!r}, not a {kind!r}"
            )
        return dict(reply.result)

    def pending(self) -> list[RemoteJob[Any]]:
        """The jobs still waiting for an answer."""
        with self._lock:
            return list(self._pending)

    def fail_pending(self, error_for: Callable[[RemoteJob[Any]], BaseException]) -> int:
        """End every waiting job with an error; how many there were."""
        return sum(1 for job in self.pending() if job.fail(error_for(job)))

    def _forget(self, job: RemoteJob[Any]) -> None:
        with self._lock:
            self._pending.discard(job)

    def close(self) -> None:
        """Stop following the node; waiting jobs fail with DeviceUnavailable. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self.fail_pending(
            lambda job: self.unavailable_error(job.request.operation, "the client was closed")
        )
        for entity in (self._liveliness, self._state_subscriber):
            with contextlib.suppress(zenoh.ZError):  # the session closed first
                entity.undeclare()
        self._alive.clear()
