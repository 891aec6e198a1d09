"""Held-out figures of the material scorers on the real SCiO scans: two protocols.

1. Leave-one-object-out (66 objects: 36 everyday objects x 10 scans, 30 substitution
   objects x 1 scan): train on all the other objects with the shipped recipe and
   seed, score the held-out object from all its scans (mean of probabilities).
2. Cross-collection: train without one whole collection (one SCiO export: another
   device, another day) and test on it, for the materials both collections hold
   (plastic: the everyday scans hold foam, ceramic, plastic and skin; the substitution
   objects metal, plastic, wood and paper).  Leave-one-object-out within one session
   overstates what a new session gets; this is the nearest the data comes to one.

Figures: 5-class material accuracy and confusion over objects of the five materials
(ceramic and skin are "other"; paper has one object, so held out nothing paper is left
to learn from), the expected calibration error of the 5-class probabilities, the
pierceability (threshold 0.5) of the material model and of the separate pierce
classifier, and phi_mat suit / not-suit accuracy and AUC per action for the three
phi_mat modes (expected suitability, the paper's dual networks, their mean).

Run: ``python bench/probe_material_loo.py [--workers 2] [--seed 0] [--folds K]
[--protocol both|loo|collections] [--json]``.  Cost: 66 + 2 trainings of the
material model and the pierce classifier; ``--folds 11`` trains 11 instead of 66.
"""

from __future__ import annotations

import argparse
import json
import time

from scorers.actions import ACTIONS, MATERIALS, load_action_materials
from scorers.io.datadir import require_data
from scorers.training import load_scans
from scorers.training import material as material_training
from scorers.training import pierce as pierce_training


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data", default=None, help="data folder (default: data_root())")
    parser.add_argument(
        "--folds", type=int, default=None,
        help="K folds grouped by object instead of leave-one-object-out (quicker)",
    )  # fmt: skip
    parser.add_argument("--protocol", choices=("both", "loo", "collections"), default="both")
    parser.add_argument("--json", action="store_true", help="print all results as JSON")
    args = parser.parse_args()

    scans = load_scans(require_data("", args.data))
    table = load_action_materials()
    results = {}
    if args.protocol in ("both", "loo"):
        folds = material_training.object_folds(scans, args.folds, args.seed)
        scheme = "leave-one-object-out" if args.folds is None else f"{len(folds)}-fold by object"
        results[scheme] = evaluate(scans, table, folds, args, None)
    if args.protocol in ("both", "collections"):
        folds = material_training.collection_folds(scans)
        shared = material_training.shared_materials(scans)
        scheme = f"cross-collection (shared: {', '.join(sorted(shared))})"
        results[scheme] = evaluate(scans, table, folds, args, shared)
    if args.json:
        print(json.dumps(results, indent=2))
        return
    for scheme, result in results.items():
        report(result["material"], result["pierce"], scheme, result["seconds"])
        print()


def evaluate(scans, table, folds, args, materials) -> dict:
    """Both models' held-out figures on ``folds`` (restricted to ``materials``)."""
    started = time.monotonic()
    material = material_training.evaluate_held_out(
        scans, table, args.seed, folds, workers=args.workers, materials=materials
    )
    pierce = pierce_training.evaluate_held_out(
        scans, args.seed, folds, workers=args.workers, materials=materials
    )
    return {"material": material, "pierce": pierce, "seconds": time.monotonic() - started}


def report(material: dict, pierce: dict, scheme: str, seconds: float) -> None:
    """Print the figures as plain tables."""
    print(f"== {scheme}: {material['phi_mat_objects']} objects ({seconds:.0f} s)\n")
    print(
        f"5-class material: {material['material_accuracy']:.1%} of "
        f"{material['material_objects']} objects (per scan {material['material_scan_accuracy']:.1%}), "
        f"ECE {material['material_ece']:.3f}"
    )
    for name, entry in material["material_per_class"].items():
        print(f"  {name:8s} {entry['correct']:2d}/{entry['objects']:2d}")
    print("  confusion (rows true, columns predicted):", " ".join(f"{m:>7s}" for m in MATERIALS))
    for name, row in zip(MATERIALS, material["material_confusion"]["counts"], strict=True):
        print(f"  {name:>41s}", " ".join(f"{count:7d}" for count in row))
    expected = material["pierceability"]
    print(
        f"\npierceability (material model, P(foam or paper)): {expected['accuracy']:.1%} "
        f"(TP {expected['true_positive']} TN {expected['true_negative']} "
        f"FP {expected['false_positive']} FN {expected['false_negative']}), AUC {_fmt(expected['auc'])}"
    )
    print(
        f"pierceability (separate pierce classifier): {pierce['accuracy']:.1%} of "
        f"{pierce['objects']} objects (TP {pierce['true_positive']} TN {pierce['true_negative']} "
        f"FP {pierce['false_positive']} FN {pierce['false_negative']})"
    )
    print(f"unfamiliar objects (scored mostly by the prior): {material['unfamiliar_objects']}")
    temperatures = material.get("temperatures") or []
    if temperatures:
        values = ", ".join(_temperature(t) for t in temperatures)
        print(f"softmax temperature per fold (fitted on its training objects only): {values}")
    print("\nphi_mat suit / not suit, mean over actions (accuracy at 0.5, AUC):")
    for mode, entry in material["phi_mat_modes"].items():
        chosen = " <- shipped" if mode == material["phi_mat_mode"] else ""
        print(f"  {mode:9s} {_pct(entry['accuracy'])} AUC {_fmt(entry['auc'])}{chosen}")
    print(
        f"  {'action':9s} {'accuracy':>8s} {'AUC':>6s} {'TP':>4s} {'TN':>4s} {'FP':>4s} {'FN':>4s}"
    )
    for action in ACTIONS:
        entry = material["phi_mat"][action]
        print(
            f"  {action:9s} {_pct(entry['accuracy']):>8s} {_fmt(entry['auc']):>6s} "
            f"{entry['true_positive']:4d} {entry['true_negative']:4d} "
            f"{entry['false_positive']:4d} {entry['false_negative']:4d}"
        )
    wrong = [
        f"{name.split('/')[-1]} ({entry['material']} -> {entry['predicted']})"
        for name, entry in material["objects"].items()
        if entry["material"] in MATERIALS and entry["material"] != entry["predicted"]
    ]
    print("\nmisclassified materials:", ", ".join(wrong) or "none")


def _temperature(value) -> str:
    if isinstance(value, list):
        return "[" + " ".join(f"{v:.2f}" for v in value) + "]"
    return f"{value:.2f}"


def _fmt(value) -> str:
    return "-" if value is None or value != value else f"{value:.3f}"


def _pct(value) -> str:
    return "-" if value is None or value != value else f"{value:.1%}"


if __name__ == "__main__":
    main()
