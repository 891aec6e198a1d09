"""The zenoh sessions of a process: opening one (:func:`open_session`), and the one
session the zenoh devices of a run share (:class:`SharedSession`, :func:`session_for`).

How a session is configured is :mod:`drivers.zenoh_common.options`; a client's link to
one device node over it is :mod:`drivers.zenoh_common.link`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import zenoh

from drivers.errors import DeviceUnavailable
from drivers.registry import SharedResources
from drivers.zenoh_common.codec import check_chunk
from drivers.zenoh_common.options import (
    CONNECTION_SETTINGS,
    ZenohOptions,
    build_config,
    listen_endpoints,
    options_from_settings,
    warn_wide_listeners,
    zenoh_error_text,
)
from scorers.errors import ConfigError

#: Key of the shared zenoh session in :class:`~drivers.registry.SharedResources`.
SESSION_RESOURCE = "zenoh.session"


_PORT_IN_USE = re.compile(r"(?:bound to|listener on) (\S+?):? .*(?:in use|os error 98)", re.I)


def open_session(options: ZenohOptions) -> zenoh.Session:
    """Open a session.

    ConfigError (exit 2) for what the user fixes in the flags: a port already in use
    (naming the endpoint and its flag), a TLS listener without its certificate;
    DeviceUnavailable (exit 3) when zenoh cannot reach what it must (no router).
    """
    config = build_config(options)
    warn_wide_listeners(config)
    try:
        return zenoh.open(config)
    except zenoh.ZError as error:
        text = zenoh_error_text(error)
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
