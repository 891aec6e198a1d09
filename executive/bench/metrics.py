"""Rank metrics of the benchmarks: where the known-good option lands in a ranking.

A rank is 1-based; candidates with equal scores share the average of their ranks; an
option scored -inf (infeasible: the executive would never try it) has no rank
(``None``). Over a list of ranks (one per set, or one per random draw):

- average rank: the mean over the ranked entries;
- rank %: the mean of ``100 * rank / size`` over the ranked entries, ``size`` being the
  number of candidates (configurations) of the entry's set;
- hits@k: the percentage of entries ranked within the first k (unranked: a miss);
- completion: the percentage of entries that are ranked at all;
- % correct (arbitration): the percentage of sets whose preferred option scored
  strictly above the other option.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

Rank = float | None
RANDOM_DRAWS = 200


def rank_of(scores: Sequence[float] | np.ndarray, index: int) -> Rank:
    """1-based rank of ``scores[index]`` (ties share the average rank); None if -inf/NaN."""
    scores = np.asarray(scores, dtype=np.float64)
    value = scores[index]
    if not math.isfinite(value):
        return None
    higher = int(np.sum(scores > value))
    tied = int(np.sum(scores == value)) - 1
    return 1.0 + higher + 0.5 * tied


def random_ranks(size: int, rng: np.random.Generator, draws: int = RANDOM_DRAWS) -> list[float]:
    """Ranks of one option under ``draws`` uniformly random orders of ``size`` candidates."""
    if size < 1:
        raise ValueError(f"a ranking needs at least one candidate, got {size}")
    return [float(r) for r in rng.integers(1, size + 1, size=draws)]


def average_rank(ranks: Sequence[Rank]) -> float | None:
    """Mean of the ranked entries (None when none is ranked)."""
    ranked = [r for r in ranks if r is not None]
    return float(np.mean(ranked)) if ranked else None


def rank_percent(ranks: Sequence[Rank], sizes: Sequence[int]) -> float | None:
    """Mean of 100 * rank / size over the ranked entries (None when none is ranked)."""
    if len(ranks) != len(sizes):
        raise ValueError("ranks and sizes must pair up")
    fractions = [100.0 * r / s for r, s in zip(ranks, sizes, strict=True) if r is not None]
    return float(np.mean(fractions)) if fractions else None


def hits_at(ranks: Sequence[Rank], k: int) -> float | None:
    """Percentage of entries ranked within the first ``k`` (None for no entries)."""
    if not ranks:
        return None
    return 100.0 * sum(r is not None and r <= k for r in ranks) / len(ranks)


def completion(ranks: Sequence[Rank]) -> float | None:
    """Percentage of entries that are ranked (feasible) at all."""
    if not ranks:
        return None
    return 100.0 * sum(r is not None for r in ranks) / len(ranks)


def percent_correct(outcomes: Sequence[float]) -> float | None:
    """Percentage of correct outcomes (1 correct, 0 wrong; means of draws allowed)."""
    if not outcomes:
        return None
    return 100.0 * float(np.mean(outcomes))


def scored_above(preferred: float, other: float) -> bool:
    """Whether the preferred option scored strictly above the other (ties are wrong)."""
    if math.isnan(preferred) or math.isnan(other):
        return False
    return preferred > other


@dataclass(frozen=True)
class RankMetrics:
    """Every rank metric of one condition over a group of sets."""

    entries: int
    average_rank: float | None
    rank_percent: float | None
    hit1: float | None
    hit5: float | None
    completion: float | None

    def to_json(self) -> dict[str, float | int | None]:
        return {
            key: (round(value, 4) if isinstance(value, float) else value)
            for key, value in asdict(self).items()
        }


def rank_metrics(ranks: Sequence[Rank], sizes: Sequence[int]) -> RankMetrics:
    """All metrics of a list of ranks with the size of each entry's ranking."""
    return RankMetrics(
        entries=len(ranks),
        average_rank=average_rank(ranks),
        rank_percent=rank_percent(ranks, sizes),
        hit1=hits_at(ranks, 1),
        hit5=hits_at(ranks, 5),
        completion=completion(ranks),
    )


def index_of(ranking: Sequence[Any], objects: Sequence[str]) -> int:
    """Position in ``ranking`` (candidates) of the candidate made of exactly ``objects``."""
    wanted = tuple(objects)
    for index, candidate in enumerate(ranking):
        if tuple(candidate.objects) == wanted:
            return index
    raise ValueError(f"no candidate {' + '.join(wanted)} in the ranking")


def summarize_ranks(
    records: Sequence[Mapping[str, Any]], conditions: Sequence[str]
) -> dict[str, Any]:
    """Metrics per condition, overall and per action, from the sets' records.

    Each record carries ``action``, ``n_candidates`` and ``ranks[condition]``: a list
    of ranks (one, or one per random draw).
    """
    actions = sorted({record["action"] for record in records})
    groups = {"overall": list(records)}
    groups.update({action: [r for r in records if r["action"] == action] for action in actions})
    summary: dict[str, Any] = {"overall": {}, "per_action": {}}
    for group, members in groups.items():
        metrics = {}
        for condition in conditions:
            ranks = [rank for record in members for rank in record["ranks"][condition]]
            sizes = [
                record["n_candidates"] for record in members for _ in record["ranks"][condition]
            ]
            metrics[condition] = rank_metrics(ranks, sizes).to_json()
        if group == "overall":
            summary["overall"] = metrics
        else:
            summary["per_action"][group] = metrics
    return summary
