"""One ranking of every substitute and construction for an action.

The search space is the n objects as substitutes plus the nPm ordered m-tuples
(action part, handle, ...) as constructions (m = 2 in the paper). Everything a
network computes is computed in batches: ESF, the material, pierceability and
part-shape networks run once over all objects, and the joint shape network once
over all composite clouds; candidate scores are then gathered by index. Only the
geometry of attachment (closest points between aligned parts) is per candidate.

The models are passed in through the Protocols below so tests can use small fakes;
:meth:`ScoringModels.load` wires the shipped ones.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from scorers.actions import PIERCEABLE_MATERIALS, check_action, load_action_materials
from scorers.alignment import CanonicalTool, handle_pose, head_pose
from scorers.arbitration import Strategy, arbitrate
from scorers.attachment import (
    NO_CAPABILITIES,
    PIERCEABLE_THRESHOLD,
    AlignedPart,
    Attachment,
    Capabilities,
    PartGeometry,
    attach,
    parse_capabilities,
    phi_att,
)
from scorers.candidate import Candidate, attachment_name
from scorers.choices import Choice
from scorers.errors import ConfigError, InputError
from scorers.graspability import Gripper, graspability, with_footprint
from scorers.grasps import grasp_sites, rim_sites
from scorers.objectives import phi_cons, phi_cons_joint, phi_shape_independent, phi_subs

N_WAVELENGTHS = 331
# Attachment geometry works on at most this many points per object (seeded subsample).
GEOMETRY_POINTS = 1024


#: The material models :meth:`ScoringModels.load` offers, and their weights' names.
MATERIAL_DOMAINS = {"real": "material", "sim": "material_sim"}
#: The shape scorers :meth:`ScoringModels.load` offers.
SHAPE_DOMAINS: tuple[str, ...] = ("toolweb", "sim")


class MaterialScorer(Protocol):
    def phi_mat(self, spectra: np.ndarray, action: str) -> np.ndarray: ...


class PierceScorer(Protocol):
    def probability(self, spectra: np.ndarray) -> np.ndarray: ...


class JointShapeScorer(Protocol):
    def phi_shape(self, esf: np.ndarray, action: str) -> np.ndarray: ...


class PartShapeScorer(Protocol):
    def p_part(self, esf: np.ndarray, action: str) -> np.ndarray: ...

    def p_handle(self, esf: np.ndarray, action: str) -> np.ndarray: ...


FeatureFunction = Callable[[np.ndarray], np.ndarray]
CanonicalToolFunction = Callable[[str], CanonicalTool]


@dataclass
class ScoringModels:
    """Everything :func:`rank_candidates` needs besides the observations."""

    material: MaterialScorer
    pierce: PierceScorer
    joint_shape: JointShapeScorer
    part_shape: PartShapeScorer
    canonical_tool: CanonicalToolFunction
    features: FeatureFunction

    @classmethod
    def load(
        cls, *, esf_seed: int = 0, shape: str = "toolweb", material: str = "real"
    ) -> ScoringModels:
        """The shipped models, ESF with a fixed seed, canonical tools from the shape data.

        ``shape`` picks the shape scorers: "toolweb" (the networks trained on real
        ToolWeb scans, features = ESF), "sim" (:mod:`scorers.sim_shape`, learned from
        the simulator's trials; features = ESF + extents, clouds with z up), or the path
        of another sim-domain model (a ``sim_shape.pt`` or the folder holding it).
        ``material`` picks the material model: "real" (trained on every real scan) or
        "sim" (trained without the real objects the simulated SCiO scans: for runs
        whose spectra come from the simulator).
        """
        from scorers import esf as esf_module
        from scorers import shape as shape_module
        from scorers.material import MaterialModel

        def canonical(action: str) -> CanonicalTool:
            record = shape_module.canonical_tool_record(action)
            return CanonicalTool.from_cloud(record.points, action=action, head_mask=record.head)

        sim_path = _sim_model_path(shape)
        if shape == "toolweb":
            joint_shape = shape_module.JointShapeModel.load()
            part_shape = shape_module.PartShapeModel.load()

            def features(points: np.ndarray) -> np.ndarray:
                return esf_module.esf(points, seed=esf_seed)
        else:
            from scorers.sim_shape import SimShapeModel, WithToolwebFallback, descriptor

            joint_shape = part_shape = WithToolwebFallback(
                SimShapeModel.load(sim_path),
                shape_module.JointShapeModel.load(),
                shape_module.PartShapeModel.load(),
            )

            def features(points: np.ndarray) -> np.ndarray:
                return descriptor(points, esf_seed=esf_seed)

        if material not in MATERIAL_DOMAINS:
            raise ConfigError(f"material model {material!r}: one of {', '.join(MATERIAL_DOMAINS)}")
        material_model = MaterialModel.load(name=MATERIAL_DOMAINS[material])
        return cls(
            material=material_model,
            pierce=material_model,  # pierceability: P(foam or paper) under its classes
            joint_shape=joint_shape,
            part_shape=part_shape,
            canonical_tool=canonical,
            features=features,
        )


def _sim_model_path(shape: str) -> Path | None:
    """None for the shipped models; the path of a sim-domain model given by path."""
    if shape in SHAPE_DOMAINS:
        return None
    path = Path(shape)
    if not path.exists():
        raise ConfigError(
            f"shape scorers {shape!r}: neither one of {', '.join(SHAPE_DOMAINS)} "
            "nor an existing sim_shape model file or folder"
        )
    return path


class Mode(Choice):
    """Which kinds of candidates a ranking holds."""

    MACGYVER = "macgyver"
    CONSTRUCTION = "construction"
    SUBSTITUTION = "substitution"


@dataclass(frozen=True)
class ObservedObject:
    """One object on the table: its cloud, its SCiO scans and its capabilities."""

    name: str
    points: np.ndarray
    spectra: np.ndarray
    capabilities: Capabilities = NO_CAPABILITIES

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=np.float64)
        spectra = np.asarray(self.spectra, dtype=np.float64)
        if spectra.ndim == 1:
            spectra = spectra[None, :]
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 3:
            raise InputError(
                f"object '{self.name}': points must be (N >= 3, 3), got {points.shape}"
            )
        if spectra.ndim != 2 or spectra.shape[1] != N_WAVELENGTHS or len(spectra) == 0:
            raise InputError(
                f"object '{self.name}': spectra must be (k >= 1, {N_WAVELENGTHS}), "
                f"got {spectra.shape}"
            )
        if not np.isfinite(spectra).all():
            raise InputError(f"object '{self.name}': a spectrum contains NaN or infinite values")
        capabilities = self.capabilities
        if isinstance(capabilities, Mapping):
            parsed = parse_capabilities({self.name: capabilities}, source="capabilities")
            capabilities = parsed[self.name]
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "spectra", spectra)
        object.__setattr__(self, "capabilities", capabilities)


@dataclass(frozen=True)
class ObjectScores:
    """Per-object network outputs, one batch each (rows follow the objects' order)."""

    esf: np.ndarray
    phi_shape: np.ndarray
    phi_mat: np.ndarray
    p_part: np.ndarray | None = None
    p_handle: np.ndarray | None = None
    pierceable: np.ndarray | None = None


def object_features(
    objects: Sequence[ObservedObject],
    models: ScoringModels,
    precomputed: Mapping[str, np.ndarray] | None = None,
) -> np.ndarray:
    """ESF (n, 640) of every object, reusing ``precomputed[name]`` where given."""
    precomputed = precomputed or {}
    rows = [
        precomputed[obj.name] if obj.name in precomputed else models.features(obj.points)
        for obj in objects
    ]
    return np.stack([np.asarray(row, dtype=np.float64) for row in rows])


def mean_per_object(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Mean of per-scan values within each object's consecutive block of scans."""
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return np.add.reduceat(np.asarray(values, dtype=np.float64), starts) / counts


def score_objects(
    action: str,
    objects: Sequence[ObservedObject],
    models: ScoringModels,
    *,
    esf: np.ndarray,
    parts: bool = False,
    pierce: bool = False,
) -> ObjectScores:
    """Run each network once over all objects (all scans of all objects in one batch)."""
    scans = np.concatenate([obj.spectra for obj in objects])
    counts = np.array([len(obj.spectra) for obj in objects])
    phi_mat = mean_per_object(models.material.phi_mat(scans, action), counts)
    pierceable = mean_per_object(models.pierce.probability(scans), counts) if pierce else None
    phi_mat, pierceable = with_known_materials(action, objects, models, phi_mat, pierceable)
    p_part = p_handle = None
    if parts:
        p_part = np.asarray(models.part_shape.p_part(esf, action), dtype=np.float64)
        p_handle = np.asarray(models.part_shape.p_handle(esf, action), dtype=np.float64)
    return ObjectScores(
        esf=esf,
        phi_shape=np.asarray(models.joint_shape.phi_shape(esf, action), dtype=np.float64),
        phi_mat=phi_mat,
        p_part=p_part,
        p_handle=p_handle,
        pierceable=pierceable,
    )


def with_known_materials(
    action: str,
    objects: Sequence[ObservedObject],
    models: ScoringModels,
    phi_mat: np.ndarray,
    pierceable: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """phi_mat and pierceability with every known material in place of the prediction:
    1 if the known material suits the action (is pierceable), else 0."""
    known = [(i, obj.capabilities.material) for i, obj in enumerate(objects)]
    known = [(i, m) for i, m in known if m is not None]
    if not known:
        return phi_mat, pierceable
    table = getattr(models.material, "action_materials", None) or load_action_materials()
    phi_mat = np.array(phi_mat, dtype=np.float64)
    pierceable = None if pierceable is None else np.array(pierceable, dtype=np.float64)
    for index, material in known:
        phi_mat[index] = float(material in table[action])
        if pierceable is not None:
            pierceable[index] = float(material in PIERCEABLE_MATERIALS)
    return phi_mat, pierceable


def material_sources(objects: Sequence[ObservedObject]) -> dict[str, str]:
    """Which material each object is scored with: "known: wood" or "predicted"."""
    return {
        obj.name: f"known: {obj.capabilities.material}"
        if obj.capabilities.material is not None
        else "predicted"
        for obj in objects
    }


def construction_tuples(n: int, m: int = 2) -> np.ndarray:
    """All ordered m-tuples of distinct objects (nPm rows): (action part, handle, ...)."""
    if m < 2:
        raise ConfigError(f"a construction has at least 2 parts, got m = {m}")
    if n < m:
        return np.zeros((0, m), dtype=np.int64)
    return np.array(list(itertools.permutations(range(n), m)), dtype=np.int64)


def _geometries(
    objects: Sequence[ObservedObject],
    pierceable: np.ndarray | None,
    *,
    seed: int,
    up: tuple[float, float, float] | None = None,
) -> list[PartGeometry]:
    """Subsampled clouds and attachment facts; grasp points only if something grasps.

    With ``up`` (the clouds are views of objects lying on a table), the grasp search
    runs on the cloud closed by its footprint at its lowest level: a view from above
    never sees an object's underside, and jaws closing top to bottom would otherwise
    measure only its top face. The rims of open hollow objects (bowls, cups) are then
    grasp sites too (:func:`scorers.grasps.rim_sites`): one view never shows both sides
    of a thin wall, so the antipodal search alone finds no place there for the jaws.
    """
    graspers = {index for index, obj in enumerate(objects) if obj.capabilities.grasps}
    geometries = []
    for index, obj in enumerate(objects):
        # Grasp search is the costly part: only for parts some other object can hold.
        held = bool(graspers - {index})
        rng = np.random.default_rng(seed + index)
        points = obj.points
        if len(points) > GEOMETRY_POINTS:
            points = points[rng.choice(len(points), GEOMETRY_POINTS, replace=False)]
        sites = None
        if held and up is None:
            sites = grasp_sites(obj.points, seed=seed)
        elif held:
            closed = with_footprint(obj.points, np.asarray(up))
            sites = grasp_sites(closed, seed=seed).joined(rim_sites(obj.points, up, seed=seed))
        geometries.append(
            PartGeometry(
                name=obj.name,
                points=points,
                capabilities=obj.capabilities,
                pierceable=bool(
                    pierceable is not None and pierceable[index] >= PIERCEABLE_THRESHOLD
                ),
                grasp_points=None if sites is None else sites.centres,
                grasp_widths=None if sites is None else sites.widths,
            )
        )
    return geometries


class _Placements:
    """Each object placed once as the head and once as the handle (poses are per role)."""

    def __init__(self, geometries: list[PartGeometry], tool: CanonicalTool) -> None:
        self.heads = [AlignedPart(g, head_pose(g.points, tool)) for g in geometries]
        self.handles = [AlignedPart(g, handle_pose(g.points, tool)) for g in geometries]
        self.geometries = geometries

    def chain(self, indices: Sequence[int]) -> list[AlignedPart]:
        """Aligned parts of a candidate; handle parts beyond the first extend the handle."""
        parts = [self.heads[indices[0]], self.handles[indices[1]]]
        for index in indices[2:]:
            previous_end = parts[-1].cloud[:, 0].min()
            placed = self.handles[index]
            offset = previous_end - placed.cloud[:, 0].max()
            parts.append(
                AlignedPart(self.geometries[index], placed.pose.shifted([offset, 0.0, 0.0]))
            )
        return parts

    def composite(self, indices: Sequence[int]) -> np.ndarray:
        return np.concatenate([part.cloud for part in self.chain(indices)])


def attachments(
    tuples: np.ndarray, geometries: list[PartGeometry], tool: CanonicalTool
) -> tuple[list[Attachment], _Placements]:
    """Algorithm 2 for every construction (geometry only: no network runs here)."""
    placements = _Placements(geometries, tool)
    return [attach(placements.chain(row)) for row in tuples], placements


@dataclass(frozen=True)
class _Scored:
    """Candidates of one kind as arrays (before they become :class:`Candidate`)."""

    kind: str
    tuples: np.ndarray
    objective: np.ndarray
    shape: np.ndarray
    material: np.ndarray
    attachment: np.ndarray | None = None
    found: list[Attachment] | None = None


def rank_candidates(
    action: str,
    objects: Sequence[ObservedObject],
    *,
    mode: str | Mode = Mode.MACGYVER,
    strategy: str | Strategy = Strategy.DIRECT,
    models: ScoringModels,
    m: int = 2,
    seed: int = 0,
    features: Mapping[str, np.ndarray] | None = None,
    gripper: Gripper | None = None,
    up: tuple[float, float, float] | None = None,
) -> list[Candidate]:
    """Score every candidate of ``mode`` and return them best first, ranked from 1.

    Feasible candidates (finite score) come first by score, ties broken by their
    objective; candidates scored -inf follow with ``feasible=False``. ``features``
    may hold precomputed ESF per object name. With a ``gripper`` (and clouds in a frame
    whose ``gripper.up`` is the table's normal), a candidate whose held object the
    gripper cannot hold is infeasible too, and says why. ``up`` (default: the
    gripper's) is the table's normal in the clouds' frame: with it the grasp search
    closes each view by its footprint and looks for rims (see :func:`_geometries`).
    """
    check_action(action)
    mode, strategy = Mode.parse(mode), Strategy.parse(strategy)
    _check_names(objects)
    if not objects:
        raise InputError("no objects to rank")
    constructions = mode is not Mode.SUBSTITUTION
    esf = object_features(objects, models, features)
    scores = score_objects(
        action,
        objects,
        models,
        esf=esf,
        parts=constructions,
        pierce=constructions and any(obj.capabilities.pierces for obj in objects),
    )
    groups = []
    if mode is not Mode.CONSTRUCTION:
        groups.append(_substitutes(scores))
    if constructions:
        if up is None and gripper is not None:
            up = gripper.up
        groups.append(
            _constructions(action, objects, models, scores, strategy, m=m, seed=seed, up=up)
        )
    ranking = _ordered(groups, objects, strategy)
    if gripper is not None:
        ranking = _holdable_first(ranking, objects, gripper)
    return [replace(candidate, rank=rank) for rank, candidate in enumerate(ranking, start=1)]


def _holdable_first(
    ranking: list[Candidate], objects: Sequence[ObservedObject], gripper: Gripper
) -> list[Candidate]:
    """Candidates whose held object cannot be grasped become infeasible (order kept)."""
    held = {obj.name: graspability(obj.points, gripper) for obj in objects}
    checked = []
    for candidate in ranking:
        grasp = held[candidate.held]
        if candidate.feasible and not grasp.graspable:
            reason = f"cannot hold {grasp.reason(candidate.held, gripper)}"
            candidate = replace(candidate, score=-math.inf, feasible=False, why_infeasible=reason)
        checked.append(candidate)
    return sorted(checked, key=lambda c: not c.feasible)


def _substitutes(scores: ObjectScores) -> _Scored:
    tuples = np.arange(len(scores.phi_mat))[:, None]
    objective = phi_subs(scores.phi_shape, scores.phi_mat)
    return _Scored("substitute", tuples, objective, scores.phi_shape, scores.phi_mat)


def _constructions(
    action: str,
    objects: Sequence[ObservedObject],
    models: ScoringModels,
    scores: ObjectScores,
    strategy: Strategy,
    *,
    m: int,
    seed: int,
    up: tuple[float, float, float] | None = None,
) -> _Scored:
    tuples = construction_tuples(len(objects), m)
    tool = models.canonical_tool(action)
    geometries = _geometries(objects, scores.pierceable, seed=seed, up=up)
    found, placements = attachments(tuples, geometries, tool)
    attachment = phi_att(np.array([a.raw for a in found], dtype=np.float64))
    material = scores.phi_mat[tuples[:, 0]] if len(tuples) else np.zeros(0)
    if strategy.joint_constructions:
        shape = _joint_composite_shape(action, tuples, placements, models)
        objective = phi_cons_joint(phi_subs(shape, material), attachment)
    elif not parts_trusted(models, action):
        # The joint model's phi'_shape of the composite stands in for p(part) p(handle).
        shape = _joint_composite_shape(action, tuples, placements, models)
        objective = phi_cons(shape, material, attachment)
    else:
        shape = phi_shape_independent(scores.p_part[tuples[:, 0]], scores.p_handle[tuples[:, 1:]])
        objective = phi_cons(shape, material, attachment)
    return _Scored("construction", tuples, objective, shape, material, attachment, found)


def parts_trusted(models: ScoringModels, action: str) -> bool:
    """Whether the part classifiers may score ``action`` (models without ``trusted``
    are trusted: the sim-domain model is validated per action on its own trials)."""
    trusted = getattr(models.part_shape, "trusted", None)
    return True if trusted is None else bool(trusted(action))


def _joint_composite_shape(
    action: str, tuples: np.ndarray, placements: _Placements, models: ScoringModels
) -> np.ndarray:
    """phi'_shape of every composite cloud: ESF per composite, then one network batch."""
    if len(tuples) == 0:
        return np.zeros(0)
    composite_esf = np.stack([models.features(placements.composite(row)) for row in tuples])
    return np.asarray(models.joint_shape.phi_shape(composite_esf, action), dtype=np.float64)


def _ordered(
    groups: list[_Scored], objects: Sequence[ObservedObject], strategy: Strategy
) -> list[Candidate]:
    objective = np.concatenate([group.objective for group in groups])
    is_substitute = np.concatenate(
        [np.full(len(group.objective), group.kind == "substitute") for group in groups]
    )
    score = arbitrate(strategy, objective, is_substitute)
    candidates = [c for group in groups for c in _candidates(group, objects)]
    candidates = [
        _with_score(candidate, float(value))
        for candidate, value in zip(candidates, score, strict=True)
    ]
    # Stable sort: feasible first, then score, then objective (both descending).
    return sorted(
        candidates,
        key=lambda c: (not c.feasible, -_sortable(c.score), -_sortable(c.objective)),
    )


def _candidates(group: _Scored, objects: Sequence[ObservedObject]) -> list[Candidate]:
    names = [obj.name for obj in objects]
    candidates = []
    for row, indices in enumerate(group.tuples):
        terms: dict[str, float | None] = {
            "shape": float(group.shape[row]),
            "material": float(group.material[row]),
            "attachment": None if group.attachment is None else float(group.attachment[row]),
        }
        kind_fields: dict[str, Any] = {}
        if group.found is not None:
            found = group.found[row]
            kind_fields = {
                "attachment": attachment_name([t.value for t in found.types]),
                "attachment_points": found.points,
            }
        candidates.append(
            Candidate(
                rank=0,  # numbered once the ranking's order is final
                kind=group.kind,
                objects=tuple(names[i] for i in indices),
                score=float(group.objective[row]),
                objective=float(group.objective[row]),
                terms=terms,
                **kind_fields,
            )
        )
    return candidates


def _with_score(candidate: Candidate, score: float) -> Candidate:
    feasible = math.isfinite(score)
    why = None
    if not feasible:
        attachment = candidate.terms.get("attachment")
        unattachable = attachment is not None and attachment == -math.inf
        why = "no way to attach the parts" if unattachable else "ruled out by the arbitration"
    return replace(candidate, score=score, feasible=feasible, why_infeasible=why)


def _sortable(value: float | None) -> float:
    return value if value is not None and math.isfinite(value) else -1e300


def _check_names(objects: Sequence[ObservedObject]) -> None:
    seen: set[str] = set()
    for obj in objects:
        if obj.name in seen:
            raise InputError(f"object '{obj.name}' appears twice")
        seen.add(obj.name)
