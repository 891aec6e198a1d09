"""Score: rank every way of doing the action with the scanned objects, off the tick thread.

The ranking itself is injected as a :class:`Ranker` — scoring (phi_mat, phi_shape,
phi_att) and the arbitration strategy (the paper's Psi_rule, Psi_obj, Psi_subs) in one
call, so the tree knows nothing of the models. The real ranker wraps
``scorers.ranking.rank_candidates``; tests pass a scripted one. It runs on a worker
thread (:class:`~drivers.jobs.ThreadJob`) because model inference and attachment
search take seconds.

What a ranker returns is the record the tree keeps: :class:`scorers.candidate.Candidate`,
ranked from 1, with why an infeasible one is not to be tried and where a construction's
parts join.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from py_trees.common import Status

from drivers.jobs import Job, ThreadJob
from executive import blackboard as bb
from executive.behaviours.device_steps import JobSteps, Step
from executive.records import Observation
from scorers.candidate import Candidate
from scorers.errors import InputError, MacgyverError


class Ranker(Protocol):
    """Ranks the candidates for ``action`` with ``observations`` under ``strategy``, best
    first, each with its rank (1, 2, ...)."""

    def __call__(
        self, *, action: str, observations: Sequence[Observation], strategy: str
    ) -> Sequence[Candidate]: ...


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
        self._candidates: tuple[Candidate, ...] = ()

    def plan(self) -> list[Step]:
        """One step: rank. With no observation at all the run ends here."""
        observations = tuple(bb.get(self.board, bb.OBSERVATIONS, ()))
        if not observations:
            raise InputError("no object could be scanned, so there is nothing to rank")
        action = self.board.get(bb.ACTION)
        strategy = self.board.get(bb.STRATEGY)

        def start() -> Job[Sequence[Candidate]]:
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

    def _keep(self, candidates: Sequence[Candidate]) -> None:
        self._candidates = tuple(candidates)

    def succeeded(self) -> Status:
        """Write ``candidates``."""
        self.board.set(bb.CANDIDATES, self._candidates)
        self.feedback_message = f"{len(self._candidates)} candidates"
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
        self, *, action: str, observations: Sequence[Observation], strategy: str
    ) -> list[Candidate]:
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
