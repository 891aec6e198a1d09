"""Output conventions shared by every subcommand.

Machine-readable JSON goes to stdout with ``--json``; human output goes to stdout
otherwise; progress bars, warnings and errors go to stderr so that stdout stays
clean for pipes.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

T = TypeVar("T")


class Output:
    """What a command may print, honouring ``--json``, ``--verbose`` and ``--quiet``."""

    def __init__(self, *, json_mode: bool = False, verbosity: int = 0) -> None:
        self.json_mode = json_mode
        self.verbosity = verbosity  # -1 quiet, 0 normal, 1 verbose
        self.console = Console(file=sys.stdout, highlight=False, soft_wrap=True)
        self.err = Console(file=sys.stderr, highlight=False, soft_wrap=True)

    def json(self, payload: Any) -> None:
        """Write one JSON document on stdout."""
        sys.stdout.write(json.dumps(payload, indent=2, allow_nan=False) + "\n")
        sys.stdout.flush()

    def print(self, *objects: Any) -> None:
        """Human output on stdout (suppressed in JSON mode)."""
        if not self.json_mode:
            self.console.print(*objects)

    def info(self, message: str) -> None:
        """A progress or status line on stderr, hidden by ``--quiet``."""
        if self.verbosity >= 0:
            self.err.print(message)

    def debug(self, message: str) -> None:
        """Detail on stderr, shown with ``--verbose``."""
        if self.verbosity > 0:
            self.err.print(f"[dim]{message}[/dim]")

    def warn(self, message: str) -> None:
        """A warning on stderr (shown even with ``--quiet``)."""
        self.err.print(f"[yellow]warning:[/yellow] {message}")

    def track(self, items: Iterable[T], *, total: int | None, label: str) -> Iterator[T]:
        """Iterate with a progress bar on stderr (none with ``--quiet``)."""
        if self.verbosity < 0:
            yield from items
            return
        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        with Progress(*columns, console=self.err, transient=False) as progress:
            task = progress.add_task(label, total=total)
            for item in items:
                yield item
                progress.advance(task)
