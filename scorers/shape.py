"""Shape scoring on ESF descriptors: joint phi'_shape and independent phi_shape.

- Joint (``JointShapeModel``): one dual network per action, 640 -> 100 -> 100 -> 25,
  tanh, dropout 0.5, p = sigma(w^T (h1 - h2)^2 + beta); the action's embedding E is
  the mean f(x) over its training tools and phi'_shape(c) = sigma(w^T (E - f(c))^2
  + beta). A construction is scored on the composite cloud of its two parts aligned
  to the action's canonical tool (:func:`compose`).
- Independent (``PartShapeModel``): one small classifier per action part and one for
  ``handle``, trained on parts cut from the ToolWeb clouds (``scorers.parts``);
  phi_shape(a, h) = p_part(a) * p_handle(h).

Both read ESF vectors as ``scorers.esf.esf`` writes them; the networks see them after
:class:`FeatureScaler` (square root, then per-bin standardisation with the training
set's statistics). Weights ship in ``scorers/models/shape_*`` (written by
``scorers.training.shape.train_shape``) and are loaded lazily, once per process.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree
from scipy.special import expit

from scorers import modelio
from scorers.actions import ACTIONS, check_action
from scorers.arrays import finite_rows, numeric_rows
from scorers.errors import InputError
from scorers.nets import DualNetwork, MLPClassifier
from scorers.parts import MIN_POINTS, principal_frame

ESF_SIZE = 640
MODELS_DIR = modelio.MODELS_DIR
JOINT_NAME = "shape_joint"
PARTS_NAME = "shape_parts"
CANONICAL_FILE = "shape_canonical.npz"
HANDLE = "handle"
#: Part classifiers: one per action part, then the handle.
PART_TYPES: tuple[str, ...] = (*ACTIONS, HANDLE)


def _rounded(values: np.ndarray) -> np.ndarray:
    """Values as the model files store them (modelio.STORAGE_DTYPE, float16)."""
    tensor = torch.as_tensor(np.asarray(values, dtype=np.float32)).to(modelio.STORAGE_DTYPE)
    return tensor.double().numpy()


def validate_esf(esf: np.ndarray, *, what: str = "ESF features") -> np.ndarray:
    """Return ``esf`` as a float64 (n, 640) array, or raise InputError naming the flaw.

    A single (640,) vector is accepted and returned as (1, 640).
    """
    rows = numeric_rows(esf, ESF_SIZE, what=what, expected=f"{ESF_SIZE} ESF values per row")
    return finite_rows(rows, what=what)


@dataclass(frozen=True)
class FeatureScaler:
    """sqrt then standardise: ESF bins are small frequencies with long tails.

    The square root (a variance-stabilising transform for counts) keeps the few large
    D2/A3 bins from dominating; standardisation puts every bin on one scale.
    """

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, esf: np.ndarray) -> FeatureScaler:
        roots = np.sqrt(np.clip(esf, 0.0, None))
        # Bins that are (almost) always empty keep unit scale instead of exploding.
        return cls(mean=roots.mean(axis=0), scale=np.maximum(roots.std(axis=0), 1e-3))

    def transform(self, esf: np.ndarray) -> np.ndarray:
        roots = np.sqrt(np.clip(esf, 0.0, None))
        return ((roots - self.mean) / self.scale).astype(np.float32)

    def rounded(self) -> FeatureScaler:
        """The scaler at storage precision (float16), exactly as it ships."""
        return FeatureScaler(
            mean=_rounded(self.mean),
            scale=_rounded(self.scale),
        )

    def to_tensors(self) -> dict[str, torch.Tensor]:
        return {
            "feature_mean": torch.as_tensor(self.mean, dtype=torch.float32),
            "feature_scale": torch.as_tensor(self.scale, dtype=torch.float32),
        }

    @classmethod
    def from_arrays(cls, arrays: dict) -> FeatureScaler:
        try:
            mean, scale = _array(arrays["feature_mean"]), _array(arrays["feature_scale"])
        except KeyError as exc:
            raise InputError(f"shape model file lacks the feature scaler ({exc})") from None
        if mean.shape != (ESF_SIZE,) or scale.shape != (ESF_SIZE,):
            raise InputError(f"shape model's feature scaler has shape {mean.shape}, not (640,)")
        return cls(mean=mean, scale=scale)


class JointShapeModel:
    """phi'_shape per action from ESF features (dual networks + embeddings E)."""

    def __init__(
        self,
        networks: dict[str, DualNetwork],
        embeddings: dict[str, np.ndarray],
        scaler: FeatureScaler,
        card: dict | None = None,
    ) -> None:
        missing = [action for action in ACTIONS if action not in networks]
        if missing:
            raise InputError(f"joint shape model lacks actions: {', '.join(missing)}")
        self.networks = networks
        self.embeddings = {
            a: torch.as_tensor(e, dtype=torch.float32) for a, e in embeddings.items()
        }
        self.scaler = scaler
        self.card = card or {}
        for network in networks.values():
            network.eval()

    @classmethod
    def load(cls, path: str | Path | None = None) -> JointShapeModel:
        """The model in ``path`` (a folder or a ``.pt`` file), by default the shipped one.

        Loading is lazy (on first use) and cached per path.
        """
        return _load_joint(str(Path(path).resolve()) if path is not None else None)

    @torch.no_grad()
    def phi_shape(self, esf: np.ndarray, action: str) -> np.ndarray:
        """phi'_shape(c) in (0, 1) for each row of ``esf`` (n, 640)."""
        check_action(action)
        features = self.scaler.transform(validate_esf(esf))
        logits = self.networks[action].anchor_logits(
            self.embeddings[action], torch.from_numpy(features)
        )
        # The sigmoid in float64: far-off shapes keep distinct (tiny) scores instead of
        # all rounding to 0 in float32, so rankings do not tie.
        return expit(logits.double().numpy())

    @torch.no_grad()
    def phi_shape_all(self, esf: np.ndarray) -> dict[str, np.ndarray]:
        """phi'_shape for every action at once: ``{action: (n,)}``."""
        return {action: self.phi_shape(esf, action) for action in ACTIONS}


#: A part classifier is trusted with this many held-out positive tools and this AUC.
MIN_TRUSTED_POSITIVES = 5
MIN_TRUSTED_AUC = 0.7


class PartShapeModel:
    """p(action part | a) and p(handle | h) classifiers on ESF features of parts."""

    def __init__(
        self,
        classifiers: dict[str, MLPClassifier],
        scaler: FeatureScaler,
        card: dict | None = None,
    ) -> None:
        missing = [part for part in PART_TYPES if part not in classifiers]
        if missing:
            raise InputError(f"part shape model lacks part types: {', '.join(missing)}")
        self.classifiers = classifiers
        self.scaler = scaler
        self.card = card or {}
        for classifier in classifiers.values():
            classifier.eval()

    @classmethod
    def load(cls, path: str | Path | None = None) -> PartShapeModel:
        """The model in ``path`` (a folder or a ``.pt`` file), by default the shipped one.

        Loading is lazy (on first use) and cached per path.
        """
        return _load_parts(str(Path(path).resolve()) if path is not None else None)

    @torch.no_grad()
    def _probability(self, esf: np.ndarray, part: str, what: str) -> np.ndarray:
        features = self.scaler.transform(validate_esf(esf, what=what))
        logits = self.classifiers[part](torch.from_numpy(features))
        return expit(logits.double().numpy())

    def trusted(self, action: str) -> bool:
        """Whether ``action``'s part classifier earned trust on held-out tools: at least
        ``MIN_TRUSTED_POSITIVES`` held-out positives and an AUC of ``MIN_TRUSTED_AUC``.

        ToolWeb has 8 screwdrivers and 7 squeegees, so screw and squeegee have 2
        held-out positives each (squeegee's held-out AUC is 0.17): the ranking then
        scores constructions with the joint model on the composite instead of
        multiplying by a near-zero p(part).  A card without figures trusts every part.
        """
        figures = self.card.get("validation", {}).get("held_out_tool_parts", {}).get(action)
        if not figures:
            return True
        auc = figures.get("auc")
        return (
            figures.get("test_positives", 0) >= MIN_TRUSTED_POSITIVES
            and auc is not None
            and auc >= MIN_TRUSTED_AUC
        )

    def p_part(self, esf: np.ndarray, action: str) -> np.ndarray:
        """p(action | a): how well each row's object serves as ``action``'s action part."""
        check_action(action)
        return self._probability(esf, action, "ESF features of action parts")

    def p_handle(self, esf: np.ndarray, action: str | None = None) -> np.ndarray:
        """p(handle | h): how well each row's object serves as a handle.

        ``action`` is accepted as the ranking passes it; ToolWeb's handle classifier is
        one for all actions.
        """
        return self._probability(esf, HANDLE, "ESF features of handles")

    def phi_shape(self, part_esf: np.ndarray, handle_esf: np.ndarray, action: str) -> np.ndarray:
        """phi_shape(a, h) = p_part(a) * p_handle(h), row by row (equal row counts)."""
        part = self.p_part(part_esf, action)
        handle = self.p_handle(handle_esf)
        if part.shape != handle.shape:
            raise InputError(
                f"phi_shape needs as many handle rows as part rows, got {len(handle)} "
                f"and {len(part)}"
            )
        return part * handle


@dataclass(frozen=True)
class CanonicalTool:
    """A small cloud of a typical tool of an action, with its head/handle split."""

    action: str
    points: np.ndarray  # (k, 3) float64, centred on its centroid
    head: np.ndarray  # (k,) bool
    source: str  # the ToolWeb file it came from

    def handle_axis(self) -> np.ndarray:
        """The handle's principal axis, pointing from the handle towards the head."""
        head, handle = self.points[self.head], self.points[~self.head]
        axis = _frame(handle)[1][0]
        return -axis if (head.mean(0) - handle.mean(0)) @ axis < 0 else axis


def canonical_tool(action: str, path: str | Path | None = None) -> np.ndarray:
    """The canonical tool cloud of ``action`` (k, 3), used for PCA alignment.

    A training tool of the action (the one whose embedding is nearest E), 512 points,
    centred and scaled to 0.3 m along its principal axis. ``path``: a folder holding
    ``shape_canonical.npz`` or the file itself (default: the shipped one).
    """
    return canonical_tool_record(action, path).points.copy()


def canonical_tool_record(action: str, path: str | Path | None = None) -> CanonicalTool:
    """The canonical tool of ``action`` with its head mask and source file."""
    check_action(action)
    tools = _load_canonical(str(Path(path).resolve()) if path is not None else None)
    return tools[action]


def compose(
    action_part: np.ndarray,
    handle: np.ndarray,
    action: str,
    *,
    canonical: str | Path | None = None,
) -> np.ndarray:
    """Place two parts in the configuration of ``action``'s canonical tool.

    The canonical tool is first scaled so its handle is as long as ``handle``. Each
    part is then turned so its principal axes lie along those of the matching
    canonical part (:func:`orient_like`: of the proper rotations that map principal
    axes onto principal axes, the one whose shape overlaps the canonical part best),
    centred on it, and slid along the canonical handle axis: the handle so its
    head-side end is where the canonical handle's is, the action part so it starts
    there. Sizes are kept (the composite is in the parts' units). Returns the stacked
    cloud: action-part points first, then the handle's. ``canonical``: where the
    canonical tools are (see :func:`canonical_tool`).
    """
    handle = _points(handle, "handle")
    action_part = _points(action_part, "action part")
    canon = canonical_tool_record(action, canonical)
    head_c, handle_c = canon.points[canon.head], canon.points[~canon.head]
    along = canon.handle_axis()
    scale = _extent(handle, _frame(handle)[1][0]) / max(_extent(handle_c, along), 1e-12)
    head_c, handle_c = head_c * scale, handle_c * scale

    placed_handle = orient_like(handle, handle_c)
    # Slide along the axis so the handle ends where the canonical handle ends.
    placed_handle += along * ((handle_c @ along).max() - (placed_handle @ along).max())
    placed_part = orient_like(action_part, head_c)
    # Slide along the axis so the part starts where the handle ends.
    placed_part += along * ((placed_handle @ along).max() - (placed_part @ along).min())
    return np.vstack([placed_part, placed_handle])


# Points compared per cloud when choosing an orientation (keeps compose fast).
_ORIENT_SAMPLE = 256
# Costs within this relative margin of the best count as ties, broken by candidate
# order, so that numerically equal choices do not depend on rounding.
_TIE_MARGIN = 1e-6


def orient_like(points: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``points`` rotated (about their centroid) and moved onto ``target``'s centroid.

    Principal axes are matched up to order and sign: the first two axes may swap
    (a part can be longer or wider than the canonical one) and any two may flip. Of
    the proper rotations this allows, the one with the smallest symmetric chamfer
    distance to ``target`` (both scaled to unit RMS radius) wins.
    """
    centre, axes = _frame(points)
    target_centre, target_axes = _frame(target)
    local = (points - centre) @ axes.T
    target_local = (target - target_centre) @ target_axes.T
    wanted = np.sign(np.linalg.det(axes) * np.linalg.det(target_axes))
    tree = cKDTree(_unit_rms(_subsample(target_local)))
    probe = _unit_rms(_subsample(local))
    best, best_cost = None, np.inf
    for signed in _signed_permutations():
        if np.sign(np.linalg.det(signed)) != wanted:
            continue
        moved = probe @ signed
        cost = tree.query(moved)[0].mean() + cKDTree(moved).query(tree.data)[0].mean()
        if cost < best_cost * (1 - _TIE_MARGIN):
            best, best_cost = signed, cost
    return (local @ best) @ target_axes + target_centre


def _signed_permutations() -> list[np.ndarray]:
    """Axis maps: identity or first-two swapped, times every sign pattern."""
    return [
        np.eye(3)[list(order)] * np.array(signs, dtype=float)[:, None]
        for order in ((0, 1, 2), (1, 0, 2))
        for signs in itertools.product((1, -1), repeat=3)
    ]


def _subsample(points: np.ndarray) -> np.ndarray:
    if len(points) <= _ORIENT_SAMPLE:
        return points
    return points[np.linspace(0, len(points) - 1, _ORIENT_SAMPLE).astype(int)]


def _unit_rms(points: np.ndarray) -> np.ndarray:
    return points / max(float(np.sqrt((points**2).sum(axis=1).mean())), 1e-12)


def _extent(cloud: np.ndarray, axis: np.ndarray) -> float:
    """Length of the cloud along ``axis``."""
    return float(np.ptp(cloud @ axis))


def _points(points: np.ndarray, what: str) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3 or len(array) < 3:
        raise InputError(f"{what}: expected an (N>=3, 3) point array, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise InputError(f"{what}: point cloud has NaN or infinite coordinates")
    return array


def _frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal frame (centroid, axes as rows), also for clouds under 20 points."""
    if len(points) >= MIN_POINTS:
        return principal_frame(points)
    centroid = points.mean(0)
    _, _, axes = np.linalg.svd(points - centroid, full_matrices=False)
    return centroid, axes


# -- loading -------------------------------------------------------------------------


@functools.lru_cache(maxsize=4)
def _load_joint(path: str | None) -> JointShapeModel:
    payload, card = modelio.load_model(JOINT_NAME, path)
    config = _config(payload, path or JOINT_NAME)
    networks = {}
    for action in ACTIONS:
        network = DualNetwork(**config)
        _load_state(network, payload, action, path or JOINT_NAME)
        networks[action] = network
    embeddings = {a: _array(payload["embedding"][a]) for a in ACTIONS}
    return JointShapeModel(networks, embeddings, FeatureScaler.from_arrays(payload), card)


@functools.lru_cache(maxsize=4)
def _load_parts(path: str | None) -> PartShapeModel:
    payload, card = modelio.load_model(PARTS_NAME, path)
    config = _config(payload, path or PARTS_NAME)
    classifiers = {}
    for part in PART_TYPES:
        classifier = MLPClassifier(**config)
        _load_state(classifier, payload, part, path or PARTS_NAME)
        classifiers[part] = classifier
    return PartShapeModel(classifiers, FeatureScaler.from_arrays(payload), card)


def _config(payload: dict, where: str) -> dict:
    config = payload.get("config")
    if not isinstance(config, dict):
        raise InputError(f"{where}: shape model file has no 'config' entry")
    return config


def _load_state(module: torch.nn.Module, payload: dict, key: str, where: str) -> None:
    try:
        module.load_state_dict(payload["state"][key])
    except (KeyError, RuntimeError) as exc:
        raise InputError(f"{where}: weights for {key!r} missing or malformed ({exc})") from None


def _array(value) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.detach().double().numpy()
    return np.asarray(value, dtype=np.float64)


@functools.lru_cache(maxsize=4)
def _load_canonical(path: str | None) -> dict[str, CanonicalTool]:
    file = Path(path) if path is not None else MODELS_DIR
    file = file / CANONICAL_FILE if file.is_dir() else file
    try:
        with np.load(file, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"{file}: cannot read canonical tools ({exc})") from None
    tools = {}
    for action in ACTIONS:
        if f"{action}_points" not in arrays:
            raise InputError(f"{file}: no canonical tool for action {action!r}")
        tools[action] = CanonicalTool(
            action=action,
            points=arrays[f"{action}_points"].astype(np.float64),
            head=arrays[f"{action}_head"].astype(bool),
            source=str(arrays[f"{action}_source"]),
        )
    return tools


def clear_cache() -> None:
    """Forget loaded shape models and canonical tools (after retraining in-process)."""
    _load_joint.cache_clear()
    _load_parts.cache_clear()
    _load_canonical.cache_clear()
    modelio.clear_cache()
