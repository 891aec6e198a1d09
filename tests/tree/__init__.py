"""Tree tests: the macgyver tree with mock drivers and scripted outcomes.

Shared scaffolding: a scripted ranker, a segmenter that names objects without any
geometry, and a helper that builds and runs a tree with mock devices.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import py_trees

from drivers.arm.mock import MockArm
from drivers.camera.mock import MockCamera
from drivers.camera.protocol import CameraFrame
from drivers.registry import Devices
from drivers.scio.mock import MockScio
from executive import blackboard as bb
from executive.trees.macgyver import Timeouts, create_macgyver_tree
from executive.trees.run_loop import Run, RunReport


@dataclass(frozen=True)
class FakeCandidate:
    """What a ranker returns, the shape of scorers' Candidate."""

    kind: str
    objects: tuple[str, ...]
    score: float
    attachment: str | None = None
    terms: dict[str, float] = field(default_factory=dict)


class ScriptedRanker:
    """Returns its candidates, in order; records what it was asked."""

    def __init__(self, candidates: Sequence[FakeCandidate]) -> None:
        self.candidates = list(candidates)
        self.calls: list[tuple[str, tuple[str, ...], str]] = []

    def __call__(
        self, *, action: str, observations: Sequence[bb.Observation], strategy: str
    ) -> list[FakeCandidate]:
        self.calls.append((action, tuple(o.name for o in observations), strategy))
        return list(self.candidates)


class NamedSegmenter:
    """Finds the named objects, each a small random cloud (the camera frame is ignored)."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = list(names)

    def __call__(self, frame: CameraFrame) -> list[bb.Observation]:
        rng = np.random.default_rng(0)
        return [
            bb.Observation(name=name, points=rng.normal(size=(20, 3)) * 0.02 + [i * 0.1, 0, 0])
            for i, name in enumerate(self.names)
        ]


OBJECTS = ("foam_strip", "stick", "sponge", "spoon")

# A ranking of four candidates; tests script which of them work.
RANKING = (
    FakeCandidate(kind="construction", objects=("sponge", "stick"), score=1.8, attachment="pierce"),
    FakeCandidate(kind="substitute", objects=("spoon",), score=1.6),
    FakeCandidate(
        kind="construction", objects=("foam_strip", "stick"), score=1.5, attachment="pierce"
    ),
    FakeCandidate(kind="substitute", objects=("sponge",), score=1.2),
)


def mock_devices(
    *, arm: MockArm | None = None, scio: MockScio | None = None, camera: MockCamera | None = None
) -> Devices:
    """Mock devices, default ones where none is given."""
    return Devices(arm=arm or MockArm(), scio=scio or MockScio(), camera=camera or MockCamera())


def make_run(
    *,
    devices: Devices,
    ranking: Sequence[FakeCandidate] = RANKING,
    objects: Sequence[str] = OBJECTS,
    max_attempts: int | None = None,
    action: str = "squeegee",
    timeout: float = 20.0,
    timeouts: Timeouts | None = None,
    ranker: ScriptedRanker | None = None,
    segmenter: NamedSegmenter | None = None,
    handle_sigint: bool = False,
    postpone: bool = True,
) -> Run:
    """A run of the macgyver tree; prints the tree's structure first."""
    root = create_macgyver_tree(
        action=action,
        ranker=ranker or ScriptedRanker(ranking),
        segmenter=segmenter or NamedSegmenter(objects),
        max_attempts=max_attempts,
        timeouts=timeouts or Timeouts(),
        postpone=postpone,
    )
    print(py_trees.display.unicode_tree(root))
    return Run(
        root=root, devices=devices, action=action, timeout=timeout, handle_sigint=handle_sigint
    )


def finish(run: Run) -> RunReport:
    """Execute the run, print the final tree with statuses and the report."""
    report = run.execute()
    print(py_trees.display.unicode_tree(run.tree.root, show_status=True))
    print(report.summary())
    for attempt in report.attempts:
        print(
            f"  #{attempt.rank} {attempt.kind} {'+'.join(attempt.objects)}: {attempt.outcome} ({attempt.reason})"
        )
    return report
