"""What every zenoh backend, device node and monitor shares (docs/protocol.md).

- :mod:`drivers.zenoh_common.codec`: key expressions, the JSON envelope, the bulk
  array frame, and the wire form of values and errors (no zenoh import).
- :mod:`drivers.zenoh_common.session`: sessions from the shared connection flags
  (:func:`add_zenoh_flags`, :func:`open_session`) and a client's :class:`DeviceLink`.
- :mod:`drivers.zenoh_common.node`: :class:`DeviceNode`, which serves any Arm, Scio or
  Camera object as a zenoh device node.

The names below are the ones commands and other packages use.
"""

from drivers.zenoh_common.codec import PROTOCOL_VERSION, SCHEMA, DeviceKeys, ProtocolError
from drivers.zenoh_common.session import (
    DEFAULT_ENDPOINT,
    DEFAULT_ROBOT,
    SESSION_RESOURCE,
    ZenohOptions,
    add_zenoh_flags,
    install_session,
    open_session,
    options_from_args,
)

__all__ = [
    "DEFAULT_ENDPOINT",
    "DEFAULT_ROBOT",
    "PROTOCOL_VERSION",
    "SCHEMA",
    "SESSION_RESOURCE",
    "DeviceKeys",
    "ProtocolError",
    "ZenohOptions",
    "add_zenoh_flags",
    "install_session",
    "open_session",
    "options_from_args",
]
