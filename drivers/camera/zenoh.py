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

from drivers.camera.protocol import CameraFrame
from drivers.registry import SharedResources
from drivers.zenoh_common.client import ZenohClient, client_arguments
from drivers.zenoh_common.codec import Request, frame_from_wire
from drivers.zenoh_common.lease import LeasedClient
from drivers.zenoh_common.link import RemoteJob

DEFAULT_TIMEOUTS: dict[str, float] = {"capture": 10.0}


class ZenohCamera(LeasedClient, ZenohClient):
    """A :class:`~drivers.camera.protocol.Camera` served by a device node over zenoh
    (``connect()`` takes the node's lease: one executive at a time)."""

    kind = "camera"
    default_timeouts = DEFAULT_TIMEOUTS

    def capture(self) -> RemoteJob[CameraFrame]:
        """Capture one frame of the workspace."""
        request = Request(
            operation="capture",
            timeout_s=self.timeouts["capture"],
            controller=self.lease.controller(),
        )
        return self.link.request(
            request,
            decode=lambda reply: frame_from_wire(reply.result, reply.arrays),
            description=f"{self._name}: capture",
            on_cancel=self._send_cancel,
        )


def create(settings: Mapping[str, Any], shared: SharedResources) -> ZenohCamera:
    """The registry's factory for the "zenoh" camera backend."""
    arguments, _ = client_arguments("camera", settings, shared, defaults=DEFAULT_TIMEOUTS)
    return ZenohCamera(**arguments)
