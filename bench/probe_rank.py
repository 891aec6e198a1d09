"""Time to rank a 10-object and a 30-object scene, ESF included, and the share outside ESF.

The scenes are the 30 real objects of ``../shared/data/substitution`` (clouds and
SCiO scans); the 10-object scene is Drill_bit, Pen, Scissors and the first 7 others
by name. Every object carries magnets "anywhere", two pierce (Drill_bit, Pen) and one
grasps (Scissors), so every attachment type is scored, grasp search included (on
every object but the grasper: the one costly geometric step, timed apart). Each scene is ranked with the
shipped models under the default strategy (direct: independent shape scoring, so ESF
runs once per object) and under the substitution-based one (joint shape scoring:
one ESF per composite cloud as well).

    python bench/probe_rank.py [--repeat N]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from scorers import ranking as ranking_module
from scorers.attachment import Capabilities
from scorers.io.datadir import require_data
from scorers.io.ply import read_points
from scorers.io.scio import read_scio_csv
from scorers.ranking import ObservedObject, ScoringModels, rank_candidates

PIERCING = ("Drill_bit", "Pen")
GRASPING = ("Scissors",)


def load_objects() -> list[ObservedObject]:
    folder = require_data("substitution")
    scans = read_scio_csv(folder / "objects_scio.csv").by_object()
    objects = []
    for path in sorted((folder / "clouds").glob("*.ply")):
        name = path.stem
        capabilities = Capabilities(
            pierces=name in PIERCING, grasps=name in GRASPING, magnets="anywhere"
        )
        spectra = np.stack([scan.spectrum for scan in scans[name]])
        objects.append(ObservedObject(name, read_points(path), spectra, capabilities))
    return objects


class Timed:
    """Wraps a function (ESF, grasp search) to add up the time spent in it."""

    def __init__(self, features: Callable[[np.ndarray], np.ndarray]) -> None:
        self.features = features
        self.seconds = 0.0
        self.calls = 0

    def __call__(self, *args, **kwargs) -> np.ndarray:
        start = time.perf_counter()
        try:
            return self.features(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - start
            self.calls += 1


def time_ranking(objects, models: ScoringModels, strategy: str) -> tuple[float, ...]:
    """(total s, ESF s, ESF calls, grasp search s, candidates) of one ranking from scratch."""
    timed = Timed(models.features)
    grasps = Timed(ranking_module.grasp_sites)
    ranking_module.grasp_sites = grasps
    scoring = ScoringModels(
        material=models.material,
        pierce=models.pierce,
        joint_shape=models.joint_shape,
        part_shape=models.part_shape,
        canonical_tool=models.canonical_tool,
        features=timed,
    )
    start = time.perf_counter()
    try:
        ranking = rank_candidates("hit", objects, strategy=strategy, models=scoring)
    finally:
        ranking_module.grasp_sites = grasps.features
    total = time.perf_counter() - start
    return total, timed.seconds, timed.calls, grasps.seconds, len(ranking)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=1, help="runs per scene (best is kept)")
    args = parser.parse_args()
    objects = load_objects()
    models = ScoringModels.load()
    # Warm up: lazy model loading and torch's first call are not ranking time.
    rank_candidates("hit", objects[:3], models=models)
    special = [obj for obj in objects if obj.name in PIERCING + GRASPING]
    others = [obj for obj in objects if obj.name not in PIERCING + GRASPING]
    scenes = {10: special + others[: 10 - len(special)], 30: objects}
    print(
        "| scene | strategy | candidates | ESF calls | total (s) | ESF (s) | outside ESF "
        "| of which grasp search (s) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for count, scene in scenes.items():
        for strategy in ("direct", "substitution"):
            runs = [time_ranking(scene, models, strategy) for _ in range(args.repeat)]
            total, esf_seconds, calls, grasp_seconds, candidates = min(runs)
            share = (total - esf_seconds) / total
            print(
                f"| {count} objects | {strategy} | {candidates} | {calls} | {total:.2f} | "
                f"{esf_seconds:.2f} | {100 * share:.0f} % ({total - esf_seconds:.2f} s) | "
                f"{grasp_seconds:.2f} |"
            )


if __name__ == "__main__":
    main()
