"""The RGB-D camera of a zenoh device node (docs/protocol.md): the "zenoh" camera backend.

A capture is a query to ``macgyver/<robot>/camera/cmd/capture``; its reply carries
the depth image (float32 metres), and when the node knows them the RGB image (uint8)
and per-pixel object labels (int32), each as a little-endian array in the camera
frame, with the intrinsics, pose and label names in the JSON envelope.

Robot configuration::

    [camera]
    backend = "zenoh"
    timeouts = { capture = 5 }
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import zenoh

from drivers.camera.protocol import CameraFrame
from drivers.registry import SharedResources
from drivers.zenoh_common.codec import DeviceKeys, Request, frame_from_wire
from drivers.zenoh_common.session import (
    DeviceLink,
    RemoteJob,
    client_arguments,
)

DEFAULT_TIMEOUTS: dict[str, float] = {"capture": 10.0}
_QUICK = 2.0


class ZenohCamera:
    """A :class:`~drivers.camera.protocol.Camera` served by a device node over zenoh."""

    def __init__(
        self,
        session: zenoh.Session,
        *,
        robot: str = "sim",
        name: str = "camera",
        timeouts: Mapping[str, float] | None = None,
        connect_timeout: float = 10.0,
        reply_margin: float = 0.5,
    ) -> None:
        self._name = name
        self.timeouts = {**DEFAULT_TIMEOUTS, **dict(timeouts or {})}
        self.connect_timeout = connect_timeout
        self.link = DeviceLink(
            session, DeviceKeys(robot=robot, device="camera"), name=name, reply_margin=reply_margin
        )

    @property
    def name(self) -> str:
        """The device's name in messages."""
        return self._name

    def connect(self) -> None:
        """Wait for the node (up to ``connect_timeout``); idempotent."""
        self.link.connect(kind="camera", timeout=self.connect_timeout)

    def _send_cancel(self, job: RemoteJob[Any]) -> None:
        self.link.send(
            Request(
                operation="cancel", timeout_s=_QUICK, args={"request_id": job.request.request_id}
            )
        )

    def capture(self) -> RemoteJob[CameraFrame]:
        """Capture one frame of the workspace."""
        request = Request(operation="capture", timeout_s=self.timeouts["capture"])
        return self.link.request(
            request,
            decode=lambda reply: frame_from_wire(reply.result, reply.arrays),
            description=f"{self._name}: capture",
            on_cancel=self._send_cancel,
        )

    def close(self) -> None:
        """Stop following the node (the shared session stays open); idempotent."""
        self.link.close()


def create(settings: Mapping[str, Any], shared: SharedResources) -> ZenohCamera:
    """The registry's factory for the "zenoh" camera backend."""
    arguments, _ = client_arguments("camera", settings, shared, defaults=DEFAULT_TIMEOUTS)
    return ZenohCamera(**arguments)
