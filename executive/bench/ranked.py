"""One recorded set ranked once, and the truth's rank under every ablation of it.

The construction and substitution benchmarks differ only in the ranking mode and in
which terms their ablations keep; this is the part they share.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from executive.bench.metrics import index_of, random_ranks, rank_of
from executive.bench.parallel import WorkerState
from executive.bench.recorded import BenchSet
from scorers.candidate import Candidate
from scorers.ranking import rank_candidates

ConditionScores = Callable[[list[Candidate]], dict[str, np.ndarray]]


def ranked_set_record(
    state: WorkerState,
    bench_set: BenchSet,
    *,
    mode: str,
    conditions: ConditionScores,
    m: int = 2,
) -> tuple[list[Candidate], dict[str, Any]]:
    """Rank ``bench_set`` in ``mode``; its record: ranks per condition (and random),
    timings and the full ranking."""
    features, esf_seconds = state.features(bench_set.objects)
    start = time.perf_counter()
    ranking = rank_candidates(
        bench_set.action,
        state.dataset.members(bench_set),
        mode=mode,
        models=state.models,
        m=m,
        seed=state.options.esf_seed,
        features=features,
    )
    seconds = time.perf_counter() - start
    truth = index_of(ranking, bench_set.truth)
    ranks = {name: [rank_of(scores, truth)] for name, scores in conditions(ranking).items()}
    ranks["random"] = random_ranks(len(ranking), state.rng(bench_set))
    record = {
        **bench_set.to_json(),
        "n_candidates": len(ranking),
        "seconds": seconds,
        "esf_seconds": esf_seconds,
        "ranks": ranks,
        "ranking": [c.to_json(rank) for rank, c in enumerate(ranking, 1)],
    }
    return ranking, record


def mean_seconds(records: list[dict[str, Any]]) -> float:
    """The mean ranking time per set (0 with no sets)."""
    return round(float(np.mean([r["seconds"] for r in records])), 4) if records else 0.0
