"""A recorded run played back into a :class:`SnapshotFeed`, with pause, step and seek.

:class:`ReplayPlayer` puts the recording's snapshots into the feed at their recorded
pace divided by ``speed`` (gaps longer than ``max_gap`` seconds are shortened to it,
so a long motion does not leave the view frozen). The views read the feed as they
read a live one; the feed's status says where the replay is (``source: "replay"``,
``position``, ``count``, ``paused``, ``speed``, ``offset`` seconds from the start,
``events`` recorded up to the current snapshot).

Controls (the TUI's keys, the web page's buttons): :meth:`~ReplayPlayer.toggle`,
:meth:`~ReplayPlayer.step` (+1/-1, pauses), :meth:`~ReplayPlayer.seek` (a fraction of
the run's duration) and :meth:`~ReplayPlayer.command` (the same by name).
"""

from __future__ import annotations

import bisect
import threading
from typing import Any

from executive.monitoring.publisher import SnapshotFeed
from executive.monitoring.recorder import Recording

COMMANDS = ("play", "pause", "toggle", "step", "back", "seek", "start", "end")
_EVENTS_SHOWN = 20


class ReplayPlayer:
    """Plays ``recording`` into ``feed`` (see the module docstring)."""

    def __init__(
        self,
        recording: Recording,
        *,
        feed: SnapshotFeed | None = None,
        speed: float = 1.0,
        max_gap: float = 2.0,
        paused: bool = False,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"replay speed must be positive, got {speed}")
        self.recording = recording
        self.feed = feed or SnapshotFeed()
        self.speed = speed
        self.max_gap = max_gap
        self._times = [float(snapshot["time"]) for snapshot in recording.snapshots]
        self._condition = threading.Condition()
        self._position = 0
        self._paused = paused
        self._stopped = False
        self._thread: threading.Thread | None = None
        self._show()

    @property
    def position(self) -> int:
        """The index of the snapshot shown."""
        with self._condition:
            return self._position

    @property
    def count(self) -> int:
        """How many snapshots the recording has."""
        return len(self._times)

    @property
    def paused(self) -> bool:
        """True while paused (also once the end is reached)."""
        with self._condition:
            return self._paused

    def _show(self) -> None:
        """Put the current snapshot into the feed, with the replay's status."""
        position = self._position
        snapshot = self.recording.snapshots[position]
        when = self._times[position]
        events = self.recording.events_until(when)
        self.feed.put(snapshot, force=True)
        self.feed.set_status(
            source="replay",
            robot=snapshot["robot"],
            alive=True,
            position=position,
            count=self.count,
            paused=self._paused,
            speed=self.speed,
            offset=round(when - self._times[0], 3),
            duration=round(self.recording.duration, 3),
            events=[
                {"time": event["time"], "kind": event["kind"]} for event in events[-_EVENTS_SHOWN:]
            ],
            path=str(self.recording.path),
        )

    def _move(self, position: int, *, pause: bool | None = None) -> None:
        with self._condition:
            self._position = max(0, min(self.count - 1, position))
            if pause is not None:
                self._paused = pause
            self._show()
            self._condition.notify_all()

    def toggle(self) -> None:
        """Pause, or play on (from the start again when at the end)."""
        with self._condition:
            if self._paused and self._position == self.count - 1:
                self._position = 0
            self._paused = not self._paused
            self._show()
            self._condition.notify_all()

    def step(self, delta: int = 1) -> None:
        """Show the next (or, with -1, the previous) snapshot and pause."""
        self._move(self.position + delta, pause=True)

    def seek(self, fraction: float) -> None:
        """Jump to ``fraction`` (0..1) of the run's duration; the play state stays."""
        if fraction <= 0.0:
            self._move(0)
        elif fraction >= 1.0:
            self._move(self.count - 1)
        else:
            # The last snapshot made at or before that time.
            target = self._times[0] + fraction * (self._times[-1] - self._times[0])
            self._move(bisect.bisect_right(self._times, target) - 1)

    def command(self, name: str, value: float | None = None) -> dict[str, Any]:
        """A control by name (:data:`COMMANDS`); the replay's status afterwards."""
        if name not in COMMANDS:
            raise ValueError(f"unknown replay control {name!r} (known: {', '.join(COMMANDS)})")
        if name == "play":
            with self._condition:
                paused = self._paused
            if paused:
                self.toggle()
        elif name == "pause":
            self._move(self.position, pause=True)
        elif name == "toggle":
            self.toggle()
        elif name == "step":
            self.step(+1)
        elif name == "back":
            self.step(-1)
        elif name == "seek":
            if value is None:
                raise ValueError("seek needs a value: a fraction of the run from 0 to 1")
            self.seek(float(value))
        elif name == "start":
            self._move(0)
        else:
            self._move(self.count - 1)
        return self.feed.read()[2]

    def key(self, key: str) -> bool:
        """A key of the terminal view; False for quit."""
        if key in ("q", "Q", "\x1b"):
            return False
        actions = {
            " ": self.toggle,
            "n": lambda: self.step(+1),
            ".": lambda: self.step(+1),
            "p": lambda: self.step(-1),
            ",": lambda: self.step(-1),
            "]": lambda: self.seek(self._fraction() + 0.1),
            "[": lambda: self.seek(self._fraction() - 0.1),
        }
        if key in actions:
            actions[key]()
        elif key.isdigit():
            self.seek(int(key) / 10)
        return True

    def _fraction(self) -> float:
        span = self._times[-1] - self._times[0]
        return 0.0 if span <= 0 else (self._times[self.position] - self._times[0]) / span

    def start(self) -> None:
        """Play on a background thread."""
        self._thread = threading.Thread(target=self._play, name="replay", daemon=True)
        self._thread.start()

    def _play(self) -> None:
        with self._condition:
            while not self._stopped:
                if self._paused or self._position >= self.count - 1:
                    if not self._paused:
                        self._paused = True  # the end: pause there
                        self._show()
                    self._condition.wait()
                    continue
                position = self._position
                gap = self._times[position + 1] - self._times[position]
                delay = min(max(gap, 0.0), self.max_gap) / self.speed
                # Woken early by a control: then the position or pause changed.
                if self._condition.wait(timeout=delay):
                    continue
                if self._position == position and not self._paused:
                    self._position += 1
                    self._show()

    def finished(self) -> bool:
        """True once the last snapshot is shown."""
        return self.position == self.count - 1

    def stop(self) -> None:
        """End playing; idempotent."""
        with self._condition:
            self._stopped = True
            self._condition.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
