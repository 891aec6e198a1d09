"""Substitution benchmark on the 30 real objects of ``../shared/data/substitution``.

For each of cut, flip, hit, poke, rake and scoop, 6 seeded sets of 10 objects: one
correct substitute (an object people labelled with the action) and 9 objects not
labelled with it. Each set is ranked by Phi_subs (shape + material, through
``rank_candidates``) and by its ablations (shape only, material only, random); the
table gives hit@1, hit@5 and the average rank of the correct substitute beside the
paper's figures, as markdown on stdout.

- Shape: the shipped joint shape model (trained on ToolWeb only, so these 30 objects
  are unseen), on ESF of each object's cloud (``--esf-seed``, default 0).
- Material: leave-one-object-out. For every object, a material model is trained on
  all the scans except that object's and scores its scan; phi_mat of the object in
  any set comes from the model that never saw it.
- Random: the average over 200 seeded random orders per set (its expectation is
  hit@1 10 %, hit@5 50 %, average rank 5.5 with 10 objects).

    python bench/substitution.py [--seed N] [--esf-seed N] [--material-cache FILE.json]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scorers.esf import esf
from scorers.io.datadir import require_data
from scorers.io.ply import read_points
from scorers.io.scio import read_scio_csv
from scorers.ranking import ObservedObject, ScoringModels, rank_candidates
from scorers.shape import JointShapeModel

BENCH_ACTIONS = ("cut", "flip", "hit", "poke", "rake", "scoop")
SETS_PER_ACTION = 6
SET_SIZE = 10
RANDOM_DRAWS = 200
MATERIAL_SOURCES = (
    "training/material.py",
    "training/__init__.py",
    "material.py",
    "spectra.py",
    "nets.py",
    "data/action_materials.toml",
)
CONDITIONS = ("shape + material", "shape only", "material only", "random")
# The paper's figures (hit@1 %, hit@5 %, average rank; None where not reported).
PAPER = {
    "shape + material": (53, 86, 2.0),
    "shape only": (28, 67, None),
    "material only": (22, 58, None),
    "random": (5, 14, None),
}


@dataclass(frozen=True)
class BenchObject:
    name: str
    points: np.ndarray
    spectra: np.ndarray
    actions: frozenset[str]


def parse_actions(cell: str) -> frozenset[str]:
    """'hit', ' hit' or '[cut, flip]' -> the set of action names."""
    return frozenset(a.strip() for a in cell.strip().strip("[]").split(",") if a.strip())


def load_objects() -> list[BenchObject]:
    folder = require_data("substitution")
    groups = read_scio_csv(folder / "objects_scio.csv").by_object()
    objects = []
    for name in sorted(groups):
        scans = groups[name]
        actions = parse_actions(scans[0].attributes.get("Action", ""))
        spectra = np.stack([scan.spectrum for scan in scans])
        objects.append(
            BenchObject(name, read_points(folder / "clouds" / f"{name}.ply"), spectra, actions)
        )
    return objects


def benchmark_sets(objects: list[BenchObject], seed: int) -> list[tuple[str, int, list[int]]]:
    """(action, index of the correct object, the 10 indices) for every set.

    The 6 sets of an action take 6 different correct objects (every action has at
    least 6) and 9 objects not labelled with the action, drawn with a seeded RNG.
    """
    sets = []
    for action_index, action in enumerate(BENCH_ACTIONS):
        rng = np.random.default_rng([seed, action_index])
        positives = [i for i, obj in enumerate(objects) if action in obj.actions]
        negatives = [i for i, obj in enumerate(objects) if action not in obj.actions]
        chosen = rng.permutation(positives)
        for k in range(SETS_PER_ACTION):
            positive = int(chosen[k % len(chosen)])
            members = [positive, *rng.choice(negatives, SET_SIZE - 1, replace=False).tolist()]
            sets.append((action, positive, [int(i) for i in rng.permutation(members)]))
    return sets


def rank_of(scores: np.ndarray, correct: int) -> float:
    """1-based rank of ``scores[correct]`` (ties share the average rank)."""
    higher = np.sum(scores > scores[correct])
    tied = np.sum(scores == scores[correct]) - 1
    return 1.0 + higher + 0.5 * tied


class PrecomputedMaterial:
    """A material scorer that returns leave-one-object-out scores looked up per scan."""

    def __init__(self, table: dict[bytes, dict[str, float]]) -> None:
        self.table = table

    def phi_mat(self, spectra: np.ndarray, action: str) -> np.ndarray:
        return np.array([self.table[np.asarray(row).tobytes()][action] for row in spectra])


class NotNeeded:
    """Stands in for a model the substitution ranking must not use."""

    def __getattr__(self, name: str):
        raise AssertionError(f"the substitution benchmark used {name}, which it should not")

    def __call__(self, *args, **kwargs):
        raise AssertionError("the substitution benchmark computed features it was given")


def leave_one_object_out_material(
    objects: list[BenchObject], *, seed: int
) -> dict[str, dict[str, np.ndarray]]:
    """phi_mat per action of every scan of every object, from a model that never saw it.

    Uses helper code of the material scorer: the shipped training data
    (``load_scans``: everyday objects and these 30) and ``fit_material_model``, with
    all scans of the held-out object removed before anything is fitted (the
    preprocessor's statistics included).
    """
    from scorers.actions import load_action_materials
    from scorers.training import load_scans
    from scorers.training.material import fit_material_model

    scans = load_scans(require_data(""))
    table = load_action_materials()
    scores: dict[str, dict[str, np.ndarray]] = {}
    for number, obj in enumerate(objects, 1):
        held_out = np.array([name.split("/", 1)[1] == obj.name for name in scans.objects])
        if held_out.sum() != len(obj.spectra):
            raise SystemExit(
                f"{obj.name}: {held_out.sum()} training scans, expected {len(obj.spectra)}"
            )
        model = fit_material_model(scans.subset(~held_out), table, seed, with_classifier=False)
        scores[obj.name] = {a: model.phi_mat(obj.spectra, a) for a in BENCH_ACTIONS}
        log(f"  material model {number}/{len(objects)} (without {obj.name})")
    return scores


def material_fingerprint(seed: int) -> str:
    """What the held-out material scores depend on: training code, data, seed."""
    import scorers

    digest = hashlib.sha256(f"seed={seed}".encode())
    package = Path(scorers.__file__).parent
    for name in MATERIAL_SOURCES:
        digest.update((package / name).read_bytes())
    for name in ("scio/everyday_objects.csv", "substitution/objects_scio.csv"):
        digest.update((require_data(name)).read_bytes())
    return digest.hexdigest()


def cached_material(
    objects: list[BenchObject], *, seed: int, cache: Path | None
) -> dict[str, dict[str, np.ndarray]]:
    fingerprint = material_fingerprint(seed)
    if cache is not None and cache.is_file():
        stored = json.loads(cache.read_text())
        if stored.get("fingerprint") == fingerprint:
            log(f"material scores from {cache}")
            return {
                name: {a: np.asarray(v) for a, v in actions.items()}
                for name, actions in stored["scores"].items()
            }
        log(f"{cache} is stale: recomputing")
    scores = leave_one_object_out_material(objects, seed=seed)
    if cache is not None:
        serial = {n: {a: v.tolist() for a, v in acts.items()} for n, acts in scores.items()}
        cache.write_text(json.dumps({"fingerprint": fingerprint, "scores": serial}))
    return scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the sets and models")
    parser.add_argument("--esf-seed", type=int, default=0, help="seed of ESF's sampling")
    parser.add_argument(
        "--material-cache",
        type=Path,
        help="reuse leave-one-object-out material scores saved here (recomputed when the "
        "material training code, the data or the seed changed)",
    )
    args = parser.parse_args()
    start = time.perf_counter()
    objects = load_objects()
    features = {obj.name: esf(obj.points, seed=args.esf_seed) for obj in objects}
    joint_shape = JointShapeModel.load()
    esf_matrix = np.stack([features[obj.name] for obj in objects])
    shape = {a: joint_shape.phi_shape(esf_matrix, a) for a in BENCH_ACTIONS}
    log(f"ESF and shape scores: {time.perf_counter() - start:.0f} s")
    per_scan = cached_material(objects, seed=args.seed, cache=args.material_cache)
    material = {
        a: np.array([per_scan[obj.name][a].mean() for obj in objects]) for a in BENCH_ACTIONS
    }
    log(f"leave-one-object-out material scores: {time.perf_counter() - start:.0f} s")
    table = {
        row.tobytes(): {a: float(per_scan[obj.name][a][k]) for a in BENCH_ACTIONS}
        for obj in objects
        for k, row in enumerate(obj.spectra)
    }
    # Substitutes only: the part-shape and pierceability models are never asked.
    models = ScoringModels(
        material=PrecomputedMaterial(table),
        pierce=NotNeeded(),
        joint_shape=joint_shape,
        part_shape=NotNeeded(),
        canonical_tool=NotNeeded(),
        features=NotNeeded(),
    )
    ranks = {condition: [] for condition in CONDITIONS}
    per_action = {condition: {a: [] for a in BENCH_ACTIONS} for condition in CONDITIONS}
    random_rng = np.random.default_rng([args.seed, 99])
    for action, correct, members in benchmark_sets(objects, args.seed):
        observed = [
            ObservedObject(objects[i].name, objects[i].points, objects[i].spectra) for i in members
        ]
        ranking = rank_candidates(
            action, observed, mode="substitution", models=models, features=features
        )
        order = [c.objects[0] for c in ranking]
        subs_rank = 1.0 + order.index(objects[correct].name)
        position = members.index(correct)
        arrays = {
            "shape only": shape[action][members],
            "material only": material[action][members],
        }
        combined = shape[action][members] + material[action][members]
        # The ranking path and the plain sum must agree (no ties in continuous scores).
        assert subs_rank == rank_of(combined, position), (action, objects[correct].name)
        results = {"shape + material": [subs_rank]}
        results.update({name: [rank_of(scores, position)] for name, scores in arrays.items()})
        # Random: many seeded draws per set, so the figure is the expectation, not luck.
        draws = random_rng.random((RANDOM_DRAWS, len(members)))
        results["random"] = [rank_of(scores, position) for scores in draws]
        for condition, values in results.items():
            ranks[condition].extend(values)
            per_action[condition][action].extend(values)
    print_tables(ranks, per_action)
    log(f"total {time.perf_counter() - start:.0f} s")


def summary(values: list[float]) -> tuple[float, float, float]:
    array = np.asarray(values)
    return 100 * np.mean(array <= 1), 100 * np.mean(array <= 5), float(array.mean())


def print_tables(
    ranks: dict[str, list[float]], per_action: dict[str, dict[str, list[float]]]
) -> None:
    count = len(ranks["shape + material"])
    print(
        f"Substitution benchmark: {count} sets of {SET_SIZE} objects "
        f"({SETS_PER_ACTION} per action), material leave-one-object-out.\n"
    )
    print(
        "| condition | hit@1 | hit@5 | average rank | paper hit@1 | paper hit@5 | paper average rank |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for condition in CONDITIONS:
        hit1, hit5, mean = summary(ranks[condition])
        paper = PAPER[condition]
        paper_rank = "-" if paper[2] is None else f"{paper[2]:.1f}"
        print(
            f"| {condition} | {hit1:.0f} % | {hit5:.0f} % | {mean:.2f} | "
            f"{paper[0]} % | {paper[1]} % | {paper_rank} |"
        )
    print("\nPer action (hit@1 / hit@5 / average rank):\n")
    print("| condition | " + " | ".join(BENCH_ACTIONS) + " |")
    print("|---|" + "---|" * len(BENCH_ACTIONS))
    for condition in CONDITIONS:
        cells = []
        for action in BENCH_ACTIONS:
            hit1, hit5, mean = summary(per_action[condition][action])
            cells.append(f"{hit1:.0f} / {hit5:.0f} / {mean:.1f}")
        print(f"| {condition} | " + " | ".join(cells) + " |")


def log(message: str) -> None:
    print(message, file=sys.stderr)


if __name__ == "__main__":
    main()
