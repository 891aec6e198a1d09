"""A scriptable camera for tests: returns a given frame after a delay, or a scripted error.

Without a frame it returns a small flat depth image (a tree test injects its own
segmenter and never looks at the pixels). Script failures through
:attr:`MockCamera.script` (operation "capture")::

    camera = MockCamera(delays={"capture": 0.2})
    camera.script.add("capture", error=DeviceTimeout(device="camera", operation="capture", seconds=1))
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from drivers.camera.protocol import CameraFrame
from drivers.jobs import Clock, Job
from drivers.mock_base import MockDevice
from drivers.registry import SharedResources, check_settings
from scorers.rgbd import CameraIntrinsics, RGBDFrame


def blank_frame() -> CameraFrame:
    """A 4x4 frame 1 m deep everywhere (no table, no objects)."""
    rgbd = RGBDFrame(
        depth=np.ones((4, 4)),
        intrinsics=CameraIntrinsics(fx=4.0, fy=4.0, cx=1.5, cy=1.5),
        camera_to_world=np.eye(4),
    )
    return CameraFrame(rgbd=rgbd)


class MockCamera(MockDevice):
    """A :class:`~drivers.camera.protocol.Camera` whose answers come from a script."""

    kind = "camera"

    def __init__(
        self,
        *,
        name: str = "camera",
        frame: CameraFrame | None = None,
        delays: Mapping[str, float] | None = None,
        default_delay: float = 0.0,
        available: bool = True,
        clock: Clock = time.monotonic,
    ) -> None:
        super().__init__(
            name=name, delays=delays, default_delay=default_delay, available=available, clock=clock
        )
        self._frame = frame

    def capture(self) -> Job[CameraFrame]:
        """The given frame (or a blank one) after the "capture" delay."""
        frame = self._frame or blank_frame()
        self.calls.append(("capture", {"key": None}))
        return self.script.job(
            "capture", key=None, description=f"{self._name}: capture", value=frame
        )


def create(settings: Mapping[str, Any], shared: SharedResources) -> MockCamera:
    """The registry's factory for the "mock" camera backend (``shared`` is unused)."""
    del shared
    return MockCamera(
        **check_settings(
            "camera",
            "mock",
            settings,
            allowed=("name", "frame", "delays", "default_delay", "available"),
        )
    )
