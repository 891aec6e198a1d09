"""One simulator scene of ``executive bench sim``: observe, rank, then let physics judge.

A scene is ``executive run --action A --objects N --seed S`` without the tree: the same
world (``drivers.sim_world.SimSession``), the same devices (the sim camera rendering
inline, the sim SCiO, the sim arm), the same segmenter and capabilities
(``executive.assembly``), the same real ranker (``ScorersRanker``, macgyver mode)
and the same feasibility filter as the tree's Drop infeasible. Then, instead of stopping at
the first tool that works, every candidate up to the rank limit is built and validated
in rank order, exactly as the tree's Build, Validate and Teardown drive the arm (pick
the substitute or the handle, attach the part, perform the action, release, reset the
workspace), and its physical outcome recorded. The result says which candidates work.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from drivers.arm.protocol import ObjectRef
from drivers.jobs import Job, wait
from drivers.sim_world import SimSession as SimSessionBase
from executive.records import Observation
from scorers.candidate import Candidate
from scorers.errors import MacgyverError

#: Scan tries per object before it is left out (the tree's Retry: 1 + scan_retries).
SCAN_TRIES = 3
#: Spare seconds a job may take beyond the tree's timeout before the trial is abandoned.
JOB_SLACK = 5.0


@dataclass(frozen=True)
class SceneSpec:
    """Which scene to run: ``make_scene(action, objects, seed)``, the ``set_index``-th of
    its action in the bench, validated up to ``limit`` candidates (None: all), ranked
    with the ``shape`` scorers (as ``executive run --shape-model``)."""

    action: str
    set_index: int
    seed: int
    objects: int
    limit: int | None
    strategy: str = "direct"
    shape: str = "sim"

    def key(self) -> str:
        """What identifies the scene in a checkpoint (a different setting is a new scene)."""
        limit = "all" if self.limit is None else str(self.limit)
        return (
            f"{self.action}/set{self.set_index}/seed{self.seed}/objects{self.objects}"
            f"/limit{limit}/{self.strategy}/{self.shape}"
        )


@dataclass(frozen=True)
class Trial:
    """One candidate built and validated: its rank, what it is, and what physics said.

    ``outcome`` is "success", "failed" (the action did not work), "build_failed" (pick
    or attach impossible) or "error" (the simulator failed: counted as not working).
    """

    rank: int
    kind: str
    objects: tuple[str, ...]
    attachment: str | None
    score: float
    outcome: str
    reason: str
    value: float | None = None
    threshold: float | None = None
    seconds: float = 0.0

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["objects"] = list(self.objects)
        for key in ("score", "value", "threshold"):
            value = data[key]
            data[key] = None if value is None or not math.isfinite(value) else round(value, 6)
        data["seconds"] = round(self.seconds, 3)
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Trial:
        values = dict(data)
        values["objects"] = tuple(values["objects"])
        values["score"] = -math.inf if values["score"] is None else float(values["score"])
        return cls(**values)


@dataclass(frozen=True)
class SceneResult:
    """Everything one scene produced (one line of the checkpoint)."""

    spec: SceneSpec
    objects: tuple[str, ...]
    observed: tuple[str, ...]
    ranking_size: int
    trials: tuple[Trial, ...]
    warnings: tuple[str, ...] = ()
    rank_seconds: float = 0.0
    seconds: float = 0.0
    known_good: dict[str, Any] = field(default_factory=dict)

    @property
    def outcomes(self) -> list[bool]:
        """Whether each validated candidate worked, in rank order."""
        return [trial.success for trial in self.trials]

    def to_json(self) -> dict[str, Any]:
        return {
            "key": self.spec.key(),
            "spec": asdict(self.spec),
            "objects": list(self.objects),
            "observed": list(self.observed),
            "ranking_size": self.ranking_size,
            "trials": [trial.to_json() for trial in self.trials],
            "warnings": list(self.warnings),
            "rank_seconds": round(self.rank_seconds, 3),
            "seconds": round(self.seconds, 3),
            "known_good": self.known_good,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SceneResult:
        return cls(
            spec=SceneSpec(**data["spec"]),
            objects=tuple(data["objects"]),
            observed=tuple(data["observed"]),
            ranking_size=int(data["ranking_size"]),
            trials=tuple(Trial.from_json(trial) for trial in data["trials"]),
            warnings=tuple(data.get("warnings", ())),
            rank_seconds=float(data.get("rank_seconds", 0.0)),
            seconds=float(data.get("seconds", 0.0)),
            known_good=dict(data.get("known_good", {})),
        )


class SimDevices:
    """The sim arm, camera (rendered inline: no mirror process) and SCiO of one world."""

    def __init__(self, session: Any) -> None:
        from drivers.arm.sim import SimArm
        from drivers.camera.sim import SimCamera
        from drivers.scio.sim import SimScioDevice

        self.session = session
        self.arm = SimArm(session)
        self.camera = SimCamera(session, render="inline")
        self.scio = SimScioDevice(session, scan_seconds=0.0)
        for device in (self.arm, self.camera, self.scio):
            device.connect()

    def close(self) -> None:
        for device in (self.arm, self.camera, self.scio):
            device.close()
        self.session.close()


def _finish(job: Job[Any], timeout: float | None) -> Any:
    """Wait for ``job`` as the tree would poll it (with a little slack on its timeout)."""
    return wait(job, timeout=(timeout if timeout is not None else 600.0) + JOB_SLACK)


def observe(devices: SimDevices, *, timeouts: Any) -> tuple[list[Observation], list[str]]:
    """Capture, segment and scan as the tree's Segment and scan loop do: the observations
    (points, spectra, catalogue capabilities) and the warnings of objects left out."""
    from executive.assembly import sim_segmenter
    from executive.behaviours.scan import check_reading

    segmenter = sim_segmenter(devices.session)
    frame = _finish(devices.camera.capture(), timeouts.capture)
    segments = segmenter(frame)
    _finish(devices.scio.white_reference(), timeouts.white_reference)
    observations, warnings = [], []
    for segment in segments:
        error = "no error recorded"
        for _ in range(SCAN_TRIES):
            try:
                reading = _finish(devices.scio.scan(target=segment.ref()), timeouts.scan)
                spectrum = check_reading(reading, target=segment.name)
            except (MacgyverError, TimeoutError) as failure:
                error = str(failure)
                continue
            observations.append(
                Observation(
                    name=segment.name,
                    points=segment.points,
                    spectra=spectrum[None, :],
                    capabilities=segment.capabilities,
                )
            )
            break
        else:
            warnings.append(f"left {segment.name!r} out: {SCAN_TRIES} scans failed ({error})")
    return observations, warnings


def feasible_ranking(
    ranker: Any, action: str, observations: Sequence[Observation], strategy: str
) -> list[Candidate]:
    """The ranking the tree would try: ranker output as blackboard entries, infeasible
    ones dropped (Drop infeasible's filter), ranks as the ranker gave them."""
    candidates = ranker(action=action, observations=observations, strategy=strategy)
    entries = [
        replace(candidate, rank=index) for index, candidate in enumerate(candidates, start=1)
    ]
    return [entry for entry in entries if entry.feasible and math.isfinite(entry.score)]


def try_candidate(
    devices: SimDevices,
    entry: Candidate,
    refs: Mapping[str, ObjectRef],
    action: str,
    *,
    timeouts: Any,
) -> Trial:
    """Build ``entry`` (Build), perform ``action`` (Validate), then tear down (Teardown).

    ``refs`` are the objects as the arm gets them (the tree: ``Observation.ref()``).
    """
    arm = devices.arm
    parts = [refs[name] for name in entry.objects]
    started = time.perf_counter()
    stage = "build"
    outcome, reason, value, threshold = "build_failed", "", None, None
    try:
        if entry.kind == "substitute":
            _finish(arm.pick(target=parts[0]), timeouts.pick)
        else:
            part, handle = parts
            _finish(arm.pick(target=handle), timeouts.pick)
            _finish(
                arm.attach(
                    part=part,
                    handle=handle,
                    attachment=entry.attachment or "grasp",
                    points=entry.attachment_points,
                ),
                timeouts.attach,
            )
        stage = "validate"
        result = _finish(arm.execute_action(action=action, tool=entry.objects), timeouts.action)
        outcome = "success" if result.success else "failed"
        reason = result.reason
        value = result.measurements.get("value")
        threshold = result.measurements.get("threshold")
    except (MacgyverError, TimeoutError) as error:
        outcome = "build_failed" if stage == "build" else "failed"
        reason = f"{stage}: {error}"
    except Exception as error:  # a pybullet error outside the driver's own handling
        outcome, reason = "error", f"{stage}: {type(error).__name__}: {error}"
    finally:
        teardown(devices, timeouts=timeouts)
    return Trial(
        rank=entry.rank,
        kind=entry.kind,
        objects=tuple(entry.objects),
        attachment=entry.attachment,
        score=float(entry.score),
        outcome=outcome,
        reason=reason,
        value=value,
        threshold=threshold,
        seconds=time.perf_counter() - started,
    )


def teardown(devices: SimDevices, *, timeouts: Any) -> None:
    """Release and reset the workspace (the tree's Teardown) for the next candidate."""
    _finish(devices.arm.release(), timeouts.release)
    _finish(devices.arm.reset_workspace(), timeouts.reset)


def run_scene(spec: SceneSpec, *, models: Any) -> SceneResult:
    """Build the world of ``spec``, observe, rank, and validate up to ``spec.limit``."""
    from drivers.sim_world import SimSession, SimWorldSettings
    from executive.assembly import make_ranker, tree_timeouts
    from executive.config import robot_config

    started = time.perf_counter()
    config = robot_config("sim")  # the run's default robot
    timeouts = tree_timeouts(config)
    session = SimSession(SimWorldSettings(action=spec.action, objects=spec.objects, seed=spec.seed))
    devices = SimDevices(session)
    try:
        observations, warnings = observe(devices, timeouts=timeouts)
        ranked_at = time.perf_counter()
        # The run's default robot: a Panda's gripper decides what can be held.
        ranker = make_ranker(models, config)
        ranking = feasible_ranking(ranker, spec.action, observations, spec.strategy)
        rank_seconds = time.perf_counter() - ranked_at
        chosen = ranking if spec.limit is None else ranking[: spec.limit]
        refs = {observation.name: observation.ref() for observation in observations}
        trials = tuple(
            try_candidate(devices, entry, refs, spec.action, timeouts=timeouts) for entry in chosen
        )
        scene = session.scene
        known_good = {
            "constructions": [[c.part, c.handle, c.attachment] for c in scene.constructions],
            "substitutes": list(scene.substitutes),
        }
        return SceneResult(
            spec=spec,
            objects=tuple(scene.object_names),
            observed=tuple(observation.name for observation in observations),
            ranking_size=len(ranking),
            trials=trials,
            warnings=tuple(warnings),
            rank_seconds=rank_seconds,
            seconds=time.perf_counter() - started,
            known_good=known_good,
        )
    finally:
        devices.close()


class SceneSession(SimSessionBase):
    """A :class:`drivers.sim_world.SimSession` for a given scene (the driver's own lays
    out a scene from settings; the example generator also needs scenes with substitutes)."""

    def __init__(self, scene: Any, *, seed: int) -> None:  # noqa: D107 - no super().__init__
        import threading

        from drivers.sim_world import SimWorldSettings
        from sim.scio import SimScio
        from sim.world import World

        self.settings = SimWorldSettings(action=scene.action, seed=seed)
        self.scene = scene
        self.lock = threading.RLock()
        self.world = World(seed=seed)
        try:
            scene.build(self.world)
            self.scio = SimScio(self.world, seed=seed)
        except BaseException:
            self.world.close()
            raise


def validate_known(
    devices: SimDevices, kind: str, objects: Sequence[str], attachment: str | None, action: str
) -> Trial:
    """Build and validate one named candidate (a known-good rule) in ``devices``' world."""
    world = devices.session.world
    refs = {}
    for name in objects:
        points = world.objects[name].points_world(512, seed=0)
        refs[name] = ObjectRef(name=name, centroid=tuple(points.mean(axis=0)), points=points)
    entry = Candidate(
        rank=0,
        kind=kind,
        objects=tuple(objects),
        score=0.0,
        attachment=attachment,  # type: ignore[arg-type]
    )
    from executive.assembly import tree_timeouts
    from executive.config import robot_config

    return try_candidate(devices, entry, refs, action, timeouts=tree_timeouts(robot_config("sim")))
