"""Every blackboard key the macgyver tree uses, who writes it and who reads it.

All keys live in the ``/macgyver`` namespace. Values are immutable: dataclasses and
tuples, replaced (never mutated in place) so that py_trees' activity stream and a
monitor see every change. The records are :mod:`executive.records` (Observation,
AttemptOutcome, Attempt, FaultRecord) and :class:`scorers.candidate.Candidate`, the
record the ranker returns. Writers and readers per key:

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
``candidates``            tuple[Candidate, ...]              Score                   DropInfeasible
                          (everything the ranker returned)
``ranking``               tuple[Candidate, ...]              DropInfeasible          the ranking loop
                          (feasible ones, in order to try)
``candidate``             Candidate being tried              the ranking loop        Build, Validate, Teardown
``attempt_outcome``       AttemptOutcome of ``candidate``    Build, Validate         the ranking loop
``attempts``              tuple[Attempt, ...]                the ranking loop        the run's report
``solution``              Candidate that worked              the ranking loop        the run's report
``warnings``              tuple[str, ...]                    LeaveOut, any           the run's report
``fault``                 FaultRecord | None                 any device behaviour    the ranking loop, the run
``end_reason``            str: why the tree ended            the step that ended it  the run's report
========================  =================================  ======================  ==========================

The blackboard is process-global in py_trees: :func:`reset` clears these keys before
a run, so one process runs one tree at a time.
"""

from __future__ import annotations

from typing import Any

import py_trees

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
