"""Every blackboard key the macgyver tree uses, and the plain dataclasses stored there.

All keys live in the ``/macgyver`` namespace. Values are immutable: dataclasses and
tuples, replaced (never mutated in place) so that py_trees' activity stream and a
monitor see every change. Writers and readers per key:

========================  =================================  ======================  ==========================
key                       value                              written by              read by
========================  =================================  ======================  ==========================
``action``                str, e.g. "squeegee"               the run (before tick)   Score, Validate
``strategy``              str: "direct", "rule",             the run                 Score
                          "substitution"
``segments``              tuple[Observation, ...]            Segment                 the scan loop
                          (points, no spectra yet)
``scan_target``           Observation being scanned          the scan loop           Scan, LeaveOut
``scan_error``            str: why the last scan of          Scan                    LeaveOut
                          ``scan_target`` failed
``observations``          tuple[Observation, ...]            Scan (appends)          Score, Build
                          (scanned objects, with spectra)
``candidates``            tuple[RankingEntry, ...]           Score                   DropInfeasible
                          (everything the ranker returned)
``ranking``               tuple[RankingEntry, ...]           DropInfeasible          the ranking loop
                          (feasible ones, in order to try)
``candidate``             RankingEntry being tried           the ranking loop        Build, Validate, Teardown
``attempt_outcome``       AttemptOutcome of ``candidate``    Build, Validate         the ranking loop
``attempts``              tuple[Attempt, ...]                the ranking loop        the run's report
``solution``              RankingEntry that worked           the ranking loop        the run's report
``warnings``              tuple[str, ...]                    LeaveOut, any           the run's report
``fault``                 FaultRecord | None                 any device behaviour    the ranking loop, the run
``end_reason``            str: why the tree ended            the step that ended it  the run's report
========================  =================================  ======================  ==========================

The blackboard is process-global in py_trees: :func:`reset` clears these keys before
a run, so one process runs one tree at a time.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import py_trees

from drivers.arm.protocol import AttachPoint, ObjectRef
from drivers.scio.protocol import SPECTRUM_LENGTH

NAMESPACE = "/macgyver"

ACTION = "action"
STRATEGY = "strategy"
SEGMENTS = "segments"
SCAN_TARGET = "scan_target"
SCAN_ERROR = "scan_error"
OBSERVATIONS = "observations"
CANDIDATES = "candidates"
RANKING = "ranking"
CANDIDATE = "candidate"
ATTEMPT_OUTCOME = "attempt_outcome"
ATTEMPTS = "attempts"
SOLUTION = "solution"
WARNINGS = "warnings"
FAULT = "fault"
END_REASON = "end_reason"

ALL_KEYS: tuple[str, ...] = (
    ACTION,
    STRATEGY,
    SEGMENTS,
    SCAN_TARGET,
    SCAN_ERROR,
    OBSERVATIONS,
    CANDIDATES,
    RANKING,
    CANDIDATE,
    ATTEMPT_OUTCOME,
    ATTEMPTS,
    SOLUTION,
    WARNINGS,
    FAULT,
    END_REASON,
)

Outcome = Literal["success", "failed", "build_failed"]
CandidateKind = Literal["substitute", "construction"]


def _no_spectra() -> np.ndarray:
    return np.empty((0, SPECTRUM_LENGTH))


@dataclass(frozen=True)
class Observation:
    """One object on the table: its segmented points and, once scanned, its spectra.

    ``points`` (N, 3) world frame; ``spectra`` (k, 331), one row per scan (k = 0
    before scanning); ``capabilities`` what the object offers for attachment when
    known: a mapping as in a capabilities file (``{"pierces": true}``,
    ``{"magnets": "anywhere"}``) or a ``scorers.attachment.Capabilities``, as the
    simulator's catalogue or a knowledge base says; empty when unknown.
    """

    name: str
    points: np.ndarray = field(repr=False)
    spectra: np.ndarray = field(default_factory=_no_spectra, repr=False)
    capabilities: Any = field(default_factory=dict)

    @property
    def centroid(self) -> tuple[float, float, float]:
        """The mean of the points."""
        x, y, z = np.asarray(self.points, dtype=np.float64).mean(axis=0)
        return (float(x), float(y), float(z))

    def ref(self) -> ObjectRef:
        """What the drivers need to act on this object."""
        return ObjectRef(name=self.name, centroid=self.centroid, points=self.points)


@dataclass(frozen=True)
class RankingEntry:
    """One candidate of the ranking: a substitute (one object) or a construction.

    A construction's ``objects`` are (action part, handle); ``attachment`` is how they
    join ("pierce", "grasp", "magnetic"; joints joined by "+" when m > 2) and
    ``attachment_points`` where; ``terms`` the objective's parts (phi_mat, phi_shape,
    phi_att, ...; None where not applicable). ``rank`` counts from 1 in the ranker's
    order.
    """

    rank: int
    kind: CandidateKind
    objects: tuple[str, ...]
    score: float
    terms: Mapping[str, float | None] = field(default_factory=dict)
    attachment: str | None = None
    attachment_points: tuple[AttachPoint, ...] = ()
    feasible: bool = True

    def label(self) -> str:
        """A short human name: "#2 construction foam_strip+stick (pierce)"."""
        how = f" ({self.attachment})" if self.attachment else ""
        return f"#{self.rank} {self.kind} {'+'.join(self.objects)}{how}"

    def to_json(self) -> dict[str, Any]:
        """The entry as JSON-ready values (non-finite scores become None)."""
        return {
            "rank": self.rank,
            "kind": self.kind,
            "objects": list(self.objects),
            "score": _finite_or_none(self.score),
            "terms": {key: _finite_or_none(value) for key, value in self.terms.items()},
            "attachment": self.attachment,
            "attachment_points": [
                {"object": point.object, "point": list(point.point)}
                for point in self.attachment_points
            ],
            "feasible": self.feasible,
        }


#: What a failed attempt blames an object for: it could not be held ("hold"), or it was
#: the action part of a construction that was built and did not work ("work").
BlameRole = Literal["hold", "work"]


@dataclass(frozen=True)
class Blame:
    """One object a failed attempt points at, and for what.

    ``attachment``: for an action part ("work"), how it was joined when it failed; the
    same part joined another way (pierced instead of grasped) is not suspected.
    """

    role: BlameRole
    object: str
    attachment: str | None = None


@dataclass(frozen=True)
class AttemptOutcome:
    """How the current candidate's attempt ended, as Build or Validate saw it.

    ``blame``: the object the failure points at, when one does (a pick that failed, an
    action that ran and did not work); the ranking loop postpones candidates that need
    that object in that role again.
    """

    outcome: Outcome
    reason: str
    blame: Blame | None = None


@dataclass(frozen=True)
class Attempt:
    """One finished attempt: which candidate, how it ended and why, how long it took."""

    rank: int
    kind: CandidateKind
    objects: tuple[str, ...]
    outcome: Outcome
    reason: str
    seconds: float

    def to_json(self) -> dict[str, Any]:
        """The attempt as in ``executive run --json``."""
        return {
            "rank": self.rank,
            "kind": self.kind,
            "objects": list(self.objects),
            "outcome": self.outcome,
            "reason": self.reason,
            "seconds": round(self.seconds, 3),
        }


@dataclass(frozen=True)
class FaultRecord:
    """A device fault that ended the run: which device, doing what, and the message."""

    device: str
    operation: str
    message: str


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not np.isfinite(value) else float(value)


def client(
    behaviour: py_trees.behaviour.Behaviour,
    *,
    read: tuple[str, ...] = (),
    write: tuple[str, ...] = (),
) -> py_trees.blackboard.Client:
    """A blackboard client for ``behaviour`` in the macgyver namespace with these keys."""
    board = behaviour.attach_blackboard_client(name=behaviour.name, namespace=NAMESPACE)
    for key in read:
        board.register_key(key=key, access=py_trees.common.Access.READ)
    for key in write:
        board.register_key(key=key, access=py_trees.common.Access.WRITE)
    return board


def get(board: py_trees.blackboard.Client, key: str, default: Any = None) -> Any:
    """The value of ``key``, or ``default`` when it is not set yet."""
    return board.get(key) if board.exists(key) else default


def append(board: py_trees.blackboard.Client, key: str, item: Any) -> None:
    """Replace the tuple under ``key`` by one with ``item`` added at the end."""
    board.set(key, (*get(board, key, ()), item))


def reset(*, action: str, strategy: str) -> None:
    """Clear every macgyver key and set the run's parameters (before the first tick)."""
    storage = py_trees.blackboard.Blackboard
    for key in ALL_KEYS:
        storage.unset(f"{NAMESPACE}/{key}")
    storage.set(f"{NAMESPACE}/{ACTION}", action)
    storage.set(f"{NAMESPACE}/{STRATEGY}", strategy)
    storage.set(f"{NAMESPACE}/{OBSERVATIONS}", ())
    storage.set(f"{NAMESPACE}/{ATTEMPTS}", ())
    storage.set(f"{NAMESPACE}/{WARNINGS}", ())
    storage.set(f"{NAMESPACE}/{FAULT}", None)


def read(key: str, default: Any = None) -> Any:
    """Read a macgyver key from outside the tree (the run loop, tests, a monitor)."""
    name = f"{NAMESPACE}/{key}"
    storage = py_trees.blackboard.Blackboard
    return storage.get(name) if storage.exists(name) else default
