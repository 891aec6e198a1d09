"""Zenoh sessions from the shared connection flags, and a client's link to one device node.

Every command that talks zenoh takes the same flags (:func:`add_zenoh_flags`):
``--connect EP`` and ``--listen EP`` (repeatable), ``--mode peer|client``,
``--zenoh-config FILE`` and ``--robot NAME`` (default ``sim``). Peers are configured
explicitly (e.g. ``tcp/127.0.0.1:7447``); multicast scouting stays off unless the
config file or ``--multicast-scouting`` asks for it, so two robots on one network
never find each other by accident. A flag overrides the file only when it is given.

Nothing listens beyond this machine unless asked: a session listens where ``--listen``
or the configuration file says, and otherwise nowhere when it connects somewhere, or on
``tcp/127.0.0.1`` (a free port) when it does not (zenoh's own default for a peer is
every interface). TLS with client certificates and access-control rules come from the
configuration file (docs/security.md, examples/security/).

:class:`DeviceLink` is the client side of docs/protocol.md for one device: it follows
the node's liveliness token, keeps the latest published state, and sends commands as
queries whose answers arrive in a :class:`RemoteJob` (a job handle that never blocks:
the zenoh callbacks complete it). A job fails promptly with DeviceUnavailable when the
node's token goes away mid-operation, with DeviceTimeout when no answer comes in time,
and with the typed error of an error reply.
"""

from __future__ import annotations

import argparse
import contextlib
import ipaddress
import json
import logging
import re
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

import zenoh

from drivers.errors import DeviceError, DeviceTimeout, DeviceUnavailable, JobCancelled, JobNotDone
from drivers.registry import SharedResources, check_settings
from drivers.zenoh_common.codec import (
    DeviceKeys,
    ErrorReply,
    ProtocolError,
    Reply,
    Request,
    check_chunk,
    decode_message,
    decode_reply,
    encode_request,
    error_from_wire,
)
from scorers.errors import ConfigError, MacgyverError

T = TypeVar("T")
_log = logging.getLogger(__name__)

DEFAULT_ROBOT = "sim"
#: Where ``serve-sim`` listens and ``run --backend hardware`` connects unless told otherwise.
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("peer", "client")
#: Where a session that connects nowhere listens unless told otherwise: loopback only.
LOOPBACK_LISTEN = "tcp/127.0.0.1:0"
#: Key of the shared zenoh session in :class:`~drivers.registry.SharedResources`.
SESSION_RESOURCE = "zenoh.session"
# A lost peer is retried quickly: a restarted device node is back within a second.
_CONNECT_RETRY = {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}
# Settings keys of a robot configuration that describe the connection, not the device.
CONNECTION_SETTINGS = ("connect", "listen", "mode", "zenoh_config", "multicast_scouting")
# What zenoh itself answers (as an error reply) when a query's timeout passes.
_ZENOH_TIMEOUT = b"Timeout"
# The query timeout of a request without one (a day: zenoh needs a finite number).
_NO_TIMEOUT = 86_400.0


@dataclass(frozen=True)
class ZenohOptions:
    """How to open a session: the shared connection flags as values."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    #: None: the configuration file's mode, else peer (a flag overrides only when given).
    mode: str | None = None
    config_file: str | None = None
    robot: str = DEFAULT_ROBOT
    multicast_scouting: bool = False
    #: The flag (or setting) that names ``listen``, for error messages ("--monitor-listen").
    listen_flag: str = "--listen"
    #: Where to listen when neither ``listen`` nor the file says (a command's well-known
    #: endpoint, e.g. the executive's monitoring one); empty: see :func:`build_config`.
    fallback_listen: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ConfigError(f"zenoh mode {self.mode!r} is not one of {', '.join(MODES)}")
        check_chunk(self.robot, what="robot name")
        for endpoint in (*self.connect, *self.listen, *self.fallback_listen):
            _check_endpoint(endpoint)
        if self.mode == "client" and not self.connect and not self.config_file:
            raise ConfigError(
                "zenoh client mode needs --connect ENDPOINT (the router or peer to talk through)"
            )

    def describe(self) -> str:
        """One line for logs and error messages."""
        mode = self.mode or ("as configured" if self.config_file else "peer")
        parts = [f"mode {mode}", f"robot {self.robot}"]
        if self.connect:
            parts.append("connect " + ", ".join(self.connect))
        if self.listen:
            parts.append("listen " + ", ".join(self.listen))
        if self.config_file:
            parts.append(f"config {self.config_file}")
        return "; ".join(parts)


def _check_endpoint(endpoint: str) -> None:
    protocol, _, address = endpoint.partition("/")
    if not protocol or not address:
        raise ConfigError(
            f"zenoh endpoint {endpoint!r} must look like PROTOCOL/ADDRESS:PORT "
            f"(e.g. {DEFAULT_ENDPOINT})"
        )


def add_zenoh_flags(parser: argparse.ArgumentParser) -> None:
    """Add the shared connection flags to a command's parser."""
    group = parser.add_argument_group("zenoh connection")
    group.add_argument(
        "--connect",
        action="append",
        metavar="EP",
        default=None,
        help=f"zenoh endpoint to connect to, e.g. {DEFAULT_ENDPOINT} (repeatable)",
    )
    group.add_argument(
        "--listen",
        action="append",
        metavar="EP",
        default=None,
        help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable); by default "
        "nothing listens beyond loopback: listening on another address (tcp/0.0.0.0:7447) "
        "lets anyone who reaches it in, unless --zenoh-config sets TLS and access control",
    )
    group.add_argument(
        "--mode",
        choices=MODES,
        default=None,
        help="zenoh session mode (default: the --zenoh-config file's, else peer)",
    )
    group.add_argument(
        "--zenoh-config",
        metavar="FILE",
        default=None,
        help="zenoh JSON5 configuration file (TLS, access control: docs/security.md); "
        "the flags above override it when they are given",
    )
    group.add_argument(
        "--robot",
        metavar="NAME",
        default=DEFAULT_ROBOT,
        help=f"robot name in the key expressions macgyver/NAME/... (default: {DEFAULT_ROBOT})",
    )
    group.add_argument(
        "--multicast-scouting",
        action="store_true",
        help="find peers by multicast scouting too (off by default: peers are explicit)",
    )


def options_from_args(
    args: argparse.Namespace,
    *,
    default_connect: Sequence[str] = (),
    default_listen: Sequence[str] = (),
) -> ZenohOptions:
    """Options from parsed flags; the command's defaults apply when neither endpoint is given
    and no configuration file is (the file's own endpoints win over the defaults)."""
    connect = tuple(args.connect or ())
    listen = tuple(args.listen or ())
    if not connect and not listen and not args.zenoh_config:
        connect, listen = tuple(default_connect), tuple(default_listen)
    return ZenohOptions(
        connect=connect,
        listen=listen,
        mode=getattr(args, "mode", None),
        config_file=args.zenoh_config,
        robot=args.robot,
        multicast_scouting=bool(getattr(args, "multicast_scouting", False)),
    )


def options_from_settings(settings: Mapping[str, Any], *, where: str) -> ZenohOptions:
    """Options from a robot configuration section (``connect``, ``listen``, ``mode``, ...)."""

    def endpoints(key: str) -> tuple[str, ...]:
        value = settings.get(key, ())
        if isinstance(value, str):
            return (value,)
        if isinstance(value, list | tuple) and all(isinstance(v, str) for v in value):
            return tuple(value)
        raise ConfigError(f"{where}: {key} must be an endpoint or a list of them, got {value!r}")

    config_file = settings.get("zenoh_config")
    if config_file is not None and not isinstance(config_file, str):
        raise ConfigError(f"{where}: zenoh_config must be a file path, got {config_file!r}")
    return ZenohOptions(
        connect=endpoints("connect"),
        listen=endpoints("listen"),
        mode=None if settings.get("mode") is None else str(settings["mode"]),
        config_file=config_file,
        robot=str(settings.get("robot", DEFAULT_ROBOT)),
        multicast_scouting=bool(settings.get("multicast_scouting", False)),
    )


def _setting(config: zenoh.Config, key: str) -> Any:
    """A configuration value (None when unset); zenoh hands it out as JSON text."""
    return json.loads(config.get_json(key))


def _zenoh_text(error: BaseException) -> str:
    """A zenoh error without the Rust source paths it carries (" at /root/.cargo/...rs:61")."""
    text = re.sub(r"\s*at /\S+\.rs:\d+\.?", "", str(error))
    return re.sub(r"\s+", " ", text).strip(" .[]")


def _default_listen() -> Any:
    """zenoh's own default listeners (per mode; a peer's is every interface)."""
    return _setting(zenoh.Config(), "listen/endpoints")


def build_config(options: ZenohOptions) -> zenoh.Config:
    """The zenoh configuration: the file (if any), then the flags that were given on top.

    Unless the flags or the file name listeners, the session listens nowhere when it
    connects somewhere, else on :data:`LOOPBACK_LISTEN`: never on every interface.
    """
    if options.config_file:
        path = Path(options.config_file)
        if not path.is_file():
            raise ConfigError(f"zenoh configuration file {path} does not exist")
        try:
            config = zenoh.Config.from_file(str(path))
        except zenoh.ZError as error:
            raise ConfigError(f"zenoh configuration file {path}: {_zenoh_text(error)}") from error
    else:
        config = zenoh.Config()
    try:
        if options.mode is not None:
            config.insert_json5("mode", json.dumps(options.mode))
        elif _setting(config, "mode") is None:
            config.insert_json5("mode", json.dumps("peer"))
        mode = _setting(config, "mode")
        if options.connect:
            config.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
        connects = bool(_setting(config, "connect/endpoints"))
        if mode == "client" and not connects:
            raise ConfigError(
                f"zenoh client mode needs --connect ENDPOINT or connect/endpoints in "
                f"{options.config_file} (the router or peer to talk through)"
            )
        if options.listen:
            config.insert_json5("listen/endpoints", json.dumps(list(options.listen)))
        elif _setting(config, "listen/endpoints") == _default_listen():
            # Neither the flags nor the file say: the command's own, else loopback only
            # (or nothing at all for a session that connects somewhere).
            if options.fallback_listen:
                listen = list(options.fallback_listen)
            else:
                listen = [] if connects or mode == "client" else [LOOPBACK_LISTEN]
            config.insert_json5("listen/endpoints", json.dumps(listen))
        # Multicast stays off unless asked for (by the flag, or by the file saying true).
        asked = options.multicast_scouting or _setting(config, "scouting/multicast/enabled") is True
        config.insert_json5("scouting/multicast/enabled", json.dumps(asked))
        if not asked and _setting(config, "scouting/delay") is None:
            # Nothing to wait for at open when peers are explicit (zenoh waits 500 ms).
            config.insert_json5("scouting/delay", "0")
        if _setting(config, "connect/retry") is None:
            config.insert_json5("connect/retry", json.dumps(_CONNECT_RETRY))
    except zenoh.ZError as error:
        raise ConfigError(
            f"zenoh configuration ({options.describe()}): {_zenoh_text(error)}"
        ) from error
    return config


def listen_endpoints(config: zenoh.Config) -> list[str]:
    """The endpoints a session opened from ``config`` listens on (for its mode)."""
    value = _setting(config, "listen/endpoints")
    if isinstance(value, dict):
        value = value.get(_setting(config, "mode") or "peer", [])
    return [str(endpoint) for endpoint in value or ()]


def beyond_loopback(endpoint: str) -> bool:
    """True when ``endpoint`` listens on an address other machines can reach."""
    address = endpoint.partition("/")[2].split("#")[0].split("?")[0]
    host = address.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return False
    try:
        return not ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name or an interface: assume it is reachable
        return True


def _warn_wide_listeners(config: zenoh.Config) -> None:
    tls = _setting(config, "transport/link/tls/enable_mtls") is True
    acl = _setting(config, "access_control/enabled") is True
    for endpoint in listen_endpoints(config):
        if not beyond_loopback(endpoint):
            continue
        secured = endpoint.split("/", 1)[0] in ("tls", "quic") and tls and acl
        if not secured:
            _log.warning(
                "zenoh listens on %s, beyond this machine, without TLS client certificates "
                "and access control: anyone who reaches it can command and watch this robot "
                "(docs/security.md)",
                endpoint,
            )


def certificate_name(options: ZenohOptions) -> str | None:
    """The common name of the client certificate a session from ``options`` presents
    (TLS with ``enable_mtls`` and ``connect_certificate``), or None."""
    config = build_config(options)
    if _setting(config, "transport/link/tls/enable_mtls") is not True:
        return None
    path = _setting(config, "transport/link/tls/connect_certificate")
    if not isinstance(path, str):
        return None
    import ssl

    # The standard library's own PEM decoder (CPython's, the one ssl's tests use).
    decode = getattr(getattr(ssl, "_ssl", None), "_test_decode_cert", None)
    if decode is None:
        _log.warning("cannot read certificate names on this Python; %s is not used", path)
        return None
    try:
        decoded = decode(path)
    except (OSError, ssl.SSLError) as error:
        raise ConfigError(f"cannot read the client certificate {path}: {error}") from error
    for entry in decoded.get("subject", ()):
        for key, value in entry:
            if key == "commonName":
                return str(value)
    return None


_PORT_IN_USE = re.compile(r"(?:bound to|listener on) (\S+?):? .*(?:in use|os error 98)", re.I)


def open_session(options: ZenohOptions) -> zenoh.Session:
    """Open a session.

    ConfigError (exit 2) for what the user fixes in the flags: a port already in use
    (naming the endpoint and its flag), a TLS listener without its certificate;
    DeviceUnavailable (exit 3) when zenoh cannot reach what it must (no router).
    """
    config = build_config(options)
    _warn_wide_listeners(config)
    try:
        return zenoh.open(config)
    except zenoh.ZError as error:
        text = _zenoh_text(error)
        clash = _PORT_IN_USE.search(text)
        if clash or "address already in use" in text.lower():
            where = clash.group(1) if clash else ", ".join(listen_endpoints(config))
            raise ConfigError(
                f"cannot listen on {where}: the port is in use (another executive, monitor "
                f"or serve-sim?); give {options.listen_flag} another endpoint, or stop what "
                "holds the port"
            ) from error
        if "listener" in text.lower():
            raise ConfigError(
                f"cannot listen ({options.listen_flag} {', '.join(listen_endpoints(config))}): "
                f"{text}; check the endpoints and transport/link/tls in the zenoh configuration"
            ) from error
        raise DeviceUnavailable(
            device="zenoh", operation="open a session", detail=f"{text} ({options.describe()})"
        ) from error


class SharedSession:
    """One zenoh session shared by the zenoh devices of a run (closed with the run)."""

    def __init__(self, session: zenoh.Session, options: ZenohOptions) -> None:
        self.session = session
        self.options = options

    def close(self) -> None:
        """Close the session; idempotent."""
        if not self.session.is_closed():
            self.session.close()


def install_session(shared: SharedResources, options: ZenohOptions) -> SharedSession:
    """Open the run's session from the command's flags and share it with the zenoh backends."""
    holder = SharedSession(open_session(options), options)
    shared.put(SESSION_RESOURCE, holder)
    return holder


def session_for(
    shared: SharedResources, settings: Mapping[str, Any], *, where: str
) -> SharedSession:
    """The shared session, opened from ``settings`` if no device opened it yet.

    Devices of one run share one session: connection settings that differ from the
    session already open are a ConfigError rather than a silent second connection.
    """
    given = {key: settings[key] for key in CONNECTION_SETTINGS if key in settings}

    def create() -> SharedSession:
        options = options_from_settings(given, where=where)
        return SharedSession(open_session(options), options)

    holder: SharedSession = shared.get_or_create(SESSION_RESOURCE, create)
    if given:
        wanted = options_from_settings(given, where=where)
        opened = holder.options
        if (wanted.connect, wanted.listen, wanted.mode, wanted.config_file) != (
            opened.connect,
            opened.listen,
            opened.mode,
            opened.config_file,
        ):
            raise ConfigError(
                f"{where}: connection settings ({wanted.describe()}) differ from the zenoh "
                f"session already open ({opened.describe()}); give them once"
            )
    return holder


def client_session(
    kind: str, settings: Mapping[str, Any], shared: SharedResources
) -> tuple[zenoh.Session, str]:
    """A zenoh backend factory's session and robot name (``robot`` setting, else the session's)."""
    holder = session_for(shared, settings, where=f"[{kind}] backend 'zenoh'")
    robot = settings.get("robot", holder.options.robot)
    if not isinstance(robot, str):
        raise ConfigError(f"[{kind}] backend 'zenoh': robot must be a name, got {robot!r}")
    return holder.session, check_chunk(robot, what="robot name")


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
        "reply_margin": float(checked.get("reply_margin", 0.5)),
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


# -- the client's link to a device node ------------------------------------------------------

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
