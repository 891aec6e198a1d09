"""The arbitration benchmark: does one ranking of both kinds put the right kind first?

An arbitration set knows a working construction, a working substitute and which of
the two is preferred. Each set is ranked in macgyver mode (substitutes and
constructions together) under each strategy of :mod:`scorers.arbitration` (rule,
direct, substitution-based) and a random one (200 seeded random orders). Per
strategy: the average rank, rank % and hits@5 of the preferred option in the
combined ranking, and % correct: how often the preferred option scored strictly
above the other one (a tie, e.g. both -inf under the rule, is wrong).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from executive.bench.metrics import (
    RANDOM_DRAWS,
    index_of,
    percent_correct,
    rank_of,
    scored_above,
    summarize_ranks,
)
from executive.bench.parallel import WorkerState
from executive.bench.recorded import ARBITRATION, CONSTRUCTION, BenchSet
from scorers.ranking import rank_candidates

KIND = ARBITRATION
# Condition name -> the scorers' strategy (None: random order).
STRATEGIES = {"rule": "rule", "direct": "direct", "substitution-based": "substitution"}
CONDITIONS = (*STRATEGIES, "random")
PAPER = {
    "direct": {"correct": 83.33},
    "substitution-based": {"correct": 60.0},
    "rule": {"correct": 20.0},
    "random": {"correct": 36.67},
}


def options_of(bench_set: BenchSet) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(preferred option's objects, the other option's objects)."""
    construction, substitution = bench_set.truth_construction, bench_set.truth_substitution
    if bench_set.preferred == CONSTRUCTION:
        return construction, substitution
    return substitution, construction


def evaluate(state: WorkerState, bench_set: BenchSet) -> dict[str, Any]:
    """Rank one set under every strategy; the preferred option's rank and correctness."""
    features, esf_seconds = state.features(bench_set.objects)
    members = state.dataset.members(bench_set)
    preferred, other = options_of(bench_set)
    ranks, correct, scores, rankings, seconds = {}, {}, {}, {}, {}
    for name, strategy in STRATEGIES.items():
        start = time.perf_counter()
        ranking = rank_candidates(
            bench_set.action,
            members,
            mode="macgyver",
            strategy=strategy,
            models=state.models,
            m=len(bench_set.truth_construction),
            seed=state.options.esf_seed,
            features=features,
        )
        seconds[name] = time.perf_counter() - start
        values = np.array([c.score for c in ranking], dtype=np.float64)
        mine, theirs = index_of(ranking, preferred), index_of(ranking, other)
        ranks[name] = [rank_of(values, mine)]
        correct[name] = [float(scored_above(values[mine], values[theirs]))]
        scores[name] = {"preferred": _finite(values[mine]), "other": _finite(values[theirs])}
        rankings[name] = [c.to_json(rank) for rank, c in enumerate(ranking, 1)]
    size = len(ranking)
    draws = state.rng(bench_set).random((RANDOM_DRAWS, size))
    ranks["random"] = [rank_of(row, mine) for row in draws]
    correct["random"] = [float(row[mine] > row[theirs]) for row in draws]
    return {
        **bench_set.to_json(),
        "n_candidates": size,
        "seconds": seconds,
        "esf_seconds": esf_seconds,
        "ranks": ranks,
        "correct": correct,
        "scores": scores,
        "rankings": rankings,
    }


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Rank metrics and % correct per strategy, overall and per action."""
    summary = summarize_ranks(records, CONDITIONS)
    groups = {"overall": records}
    groups.update(
        {action: [r for r in records if r["action"] == action] for action in summary["per_action"]}
    )
    for group, members in groups.items():
        target = summary["overall"] if group == "overall" else summary["per_action"][group]
        for condition in CONDITIONS:
            # Every set weighs the same: the mean of its draws, then the mean over sets.
            per_set = [float(np.mean(r["correct"][condition])) for r in members]
            value = percent_correct(per_set)
            target[condition]["correct"] = None if value is None else round(value, 4)
    summary["sets"] = len(records)
    summary["mean_seconds"] = {
        name: round(float(np.mean([r["seconds"][name] for r in records])), 4) if records else 0.0
        for name in STRATEGIES
    }
    return summary


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None
