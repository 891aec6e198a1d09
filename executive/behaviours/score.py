"""Score: rank every way of doing the action with the scanned objects, off the tick thread.

The ranking itself is injected as a :class:`Ranker` — scoring (phi_mat, phi_shape,
phi_att) and the arbitration strategy (the paper's Psi_rule, Psi_obj, Psi_subs) in one
call, so the tree knows nothing of the models. The real ranker wraps
``scorers.ranking.rank_candidates``; tests pass a scripted one. It runs on a worker
thread (:class:`~drivers.jobs.ThreadJob`) because model inference and attachment
search take seconds.

What a ranker returns is duck-typed (:class:`CandidateLike`), so both
``scorers.ranking.Candidate`` and :class:`~executive.blackboard.RankingEntry` fit;
:func:`entry_from_candidate` turns each into a blackboard entry ranked by position.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from py_trees.common import Status

from drivers.arm.protocol import AttachPoint
from drivers.jobs import Job, ThreadJob
from executive import blackboard as bb
from executive.behaviours.device_steps import JobSteps, Step
from macgyver.errors import MacgyverError
from scorers.errors import InputError


class CandidateLike(Protocol):
    """What the executive reads of a ranked candidate (extra fields are ignored).

    Optional: ``terms`` (mapping), ``feasible`` (bool, default: score is finite) and
    ``attachment`` or ``attachment_type`` (a string or an enum with string values).
    """

    @property
    def kind(self) -> str: ...

    @property
    def objects(self) -> Sequence[str]: ...

    @property
    def score(self) -> float: ...


class Ranker(Protocol):
    """Ranks the candidates for ``action`` with ``observations`` under ``strategy``, best first."""

    def __call__(
        self, *, action: str, observations: Sequence[bb.Observation], strategy: str
    ) -> Sequence[CandidateLike]: ...


def entry_from_candidate(candidate: CandidateLike, *, rank: int) -> bb.RankingEntry:
    """A blackboard entry for ``candidate`` at ``rank``; InputError if its kind is unknown."""
    kind = str(candidate.kind)
    if kind not in ("substitute", "construction"):
        raise InputError(
            f"ranker: candidate {rank} has kind {kind!r} (expected substitute or construction)"
        )
    attachment: Any = getattr(candidate, "attachment", None)
    if attachment is None:
        attachment = getattr(candidate, "attachment_type", None)
    score = float(candidate.score)
    terms: Mapping[str, float | None] = getattr(candidate, "terms", None) or {}
    feasible = getattr(candidate, "feasible", None)
    return bb.RankingEntry(
        rank=rank,
        kind=kind,  # type: ignore[arg-type]
        objects=tuple(candidate.objects),
        score=score,
        terms={str(key): None if value is None else float(value) for key, value in terms.items()},
        attachment=_attachment_name(attachment),
        attachment_points=tuple(
            AttachPoint(object=str(point.object), point=_xyz(point.point))
            for point in getattr(candidate, "attachment_points", ()) or ()
        ),
        feasible=math.isfinite(score) if feasible is None else bool(feasible),
    )


def _attachment_name(attachment: Any) -> str | None:
    """The attachment as a name ("pierce"); the joints of a longer chain joined by "+"."""
    if attachment is None:
        return None
    if isinstance(attachment, enum.Enum):
        return str(attachment.value)
    if isinstance(attachment, (tuple, list)):
        return "+".join(str(_attachment_name(item)) for item in attachment)
    return str(attachment)


def _xyz(point: Any) -> tuple[float, float, float]:
    x, y, z = (float(value) for value in point)
    return (x, y, z)


class Score(JobSteps):
    """Run the ranker on ``observations`` and write every candidate to ``candidates``.

    - ``setup()``: nothing to connect (the ranker was given at construction).
    - ``initialise()``: starts the ranker on a worker thread.
    - ``update()``: polls it; RUNNING until it returns.
    - ``terminate(INVALID)``: cancels the job (the ranker finishes in the background;
      its result is dropped).
    """

    def __init__(
        self, *, name: str = "Score candidates", ranker: Ranker, timeout: float | None = None
    ) -> None:
        super().__init__(
            name, read=(bb.ACTION, bb.STRATEGY, bb.OBSERVATIONS), write=(bb.CANDIDATES,)
        )
        self._ranker = ranker
        self._timeout = timeout
        self._entries: tuple[bb.RankingEntry, ...] = ()

    def plan(self) -> list[Step]:
        """One step: rank. With no observation at all the run ends here."""
        observations = tuple(bb.get(self.board, bb.OBSERVATIONS, ()))
        if not observations:
            raise InputError("no object could be scanned, so there is nothing to rank")
        action = self.board.get(bb.ACTION)
        strategy = self.board.get(bb.STRATEGY)

        def start() -> Job[Sequence[CandidateLike]]:
            return ThreadJob(
                lambda token: self._ranker(
                    action=action, observations=observations, strategy=strategy
                ),
                description=f"rank candidates for {action} ({strategy})",
            )

        return [
            Step(
                description=f"rank {len(observations)} objects for {action} ({strategy})",
                start=start,
                device="ranker",
                timeout=self._timeout,
                on_result=self._keep,
            )
        ]

    def _keep(self, candidates: Sequence[CandidateLike]) -> None:
        self._entries = tuple(
            entry_from_candidate(candidate, rank=index)
            for index, candidate in enumerate(candidates, start=1)
        )

    def succeeded(self) -> Status:
        """Write ``candidates``."""
        self.board.set(bb.CANDIDATES, self._entries)
        self.feedback_message = f"{len(self._entries)} candidates"
        return Status.SUCCESS

    def failed(self, error: MacgyverError, step: Step) -> Status:
        """A ranker error ends the run with its message."""
        self.feedback_message = f"{step.description} failed: {error}"
        self.end_run(f"ranking failed: {error}")
        return Status.FAILURE


class ScorersRanker:
    """The real :class:`Ranker`: ``scorers.ranking.rank_candidates`` on the observations.

    ``models`` default to the shipped ones (``ScoringModels.load()``), loaded on first
    use, on the worker thread, and kept for later runs; ``mode`` is "macgyver"
    (substitutes and constructions), "construction" or "substitution". ``gripper``
    (``scorers.graspability.Gripper``; observations are in the world frame, z up) marks
    candidates whose held object the hand cannot hold as infeasible; None skips that.
    """

    def __init__(
        self,
        *,
        models: Any = None,
        mode: str = "macgyver",
        m: int = 2,
        seed: int = 0,
        gripper: Any = None,
    ) -> None:
        self._models = models
        self._mode = mode
        self._m = m
        self._seed = seed
        self._gripper = gripper

    def __call__(
        self, *, action: str, observations: Sequence[bb.Observation], strategy: str
    ) -> Sequence[CandidateLike]:
        """Rank; InputError (from the scorers) names a bad observation."""
        from scorers.ranking import ObservedObject, ScoringModels, rank_candidates

        if self._models is None:
            self._models = ScoringModels.load()
        objects = [
            ObservedObject(
                name=observation.name,
                points=observation.points,
                spectra=observation.spectra,
                capabilities=observation.capabilities,
            )
            for observation in observations
        ]
        return rank_candidates(
            action,
            objects,
            mode=self._mode,
            strategy=strategy,
            models=self._models,
            m=self._m,
            seed=self._seed,
            gripper=self._gripper,
        )
