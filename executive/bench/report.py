"""Tables of a benchmark's summary beside the paper's figures; the JSON documents.

A table is plain data (:class:`TableData`) rendered either as a rich table for the
terminal or as markdown (for the README and ``docs/benchmarks.md``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.table import Table

DASH = "-"


@dataclass(frozen=True)
class TableData:
    """A titled table of strings: the first column is the row's name."""

    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]

    def to_rich(self) -> Table:
        table = Table(title=self.title)
        for index, column in enumerate(self.columns):
            table.add_column(column, justify="left" if index == 0 else "right")
        for row in self.rows:
            table.add_row(*row)
        return table

    def to_markdown(self) -> str:
        header = "| " + " | ".join(self.columns) + " |"
        rule = "|---|" + "---:|" * (len(self.columns) - 1)
        body = ["| " + " | ".join(row) + " |" for row in self.rows]
        return "\n".join([f"**{self.title}**", "", header, rule, *body])


def percent(value: float | None) -> str:
    """A percentage, one decimal (the % sign is in the column name)."""
    return DASH if value is None else f"{value:.1f}"


def number(value: float | None) -> str:
    return DASH if value is None else f"{value:.2f}"


def paper_value(value: float | None) -> str:
    """The paper's figure as printed there."""
    return DASH if value is None else f"{value:g}"


def seconds(value: float | None) -> str:
    return DASH if value is None else f"{value:.3f} s"


def _with_paper(ours: str, paper: Mapping[str, Mapping[str, float]], condition: str, key: str):
    """``ours (paper)`` where the paper gives the figure, else ours alone."""
    value = paper.get(condition, {}).get(key)
    return ours if value is None else f"{ours} ({paper_value(value)})"


def _overall(
    title: str,
    summary: Mapping[str, Any],
    paper: Mapping[str, Mapping[str, float]],
    conditions: Sequence[str],
    metrics: Sequence[tuple[str, str, Any]],
    *,
    first: str = "condition",
) -> TableData:
    """One row per condition; a column per (key, name, formatter), paper in brackets."""
    rows = tuple(
        (
            condition,
            *(
                _with_paper(kind(summary["overall"][condition][key]), paper, condition, key)
                for key, _, kind in metrics
            ),
        )
        for condition in conditions
    )
    return TableData(title, (first, *(name for _, name, _ in metrics)), rows)


def _per_action(
    summary: Mapping[str, Any], conditions: Sequence[str], title: str, key: str, kind
) -> TableData:
    """One metric: a row per action, a column per condition."""
    rows = tuple(
        (action, *(kind(metrics[condition][key]) for condition in conditions))
        for action, metrics in summary["per_action"].items()
    )
    return TableData(title, ("action", *conditions), rows)


def construction_tables(summary: Mapping[str, Any], paper, conditions) -> list[TableData]:
    """Overall per ablation (the paper's figures in brackets); per action."""
    metrics = (
        ("completion", "completion %", percent),
        ("average_rank", "avg rank", number),
        ("rank_percent", "rank %", percent),
        ("hit5", "hits@5 %", percent),
    )
    title = (
        f"Construction: {summary['sets']} sets, {summary['mean_seconds']:.3f} s per set "
        "(paper in brackets)"
    )
    per_action = _per_action(
        summary, conditions, "Construction: hits@5 % per action", "hit5", percent
    )
    ranks = _per_action(
        summary, conditions, "Construction: average rank per action", "average_rank", number
    )
    seconds_per_action = summary["mean_seconds_per_action"]
    timing = TableData(
        "Construction: mean seconds per set",
        ("action", "seconds"),
        tuple((action, seconds(value)) for action, value in seconds_per_action.items()),
    )
    return [_overall(title, summary, paper, conditions, metrics), per_action, ranks, timing]


def substitution_tables(summary: Mapping[str, Any], paper, conditions) -> list[TableData]:
    """hit@1, hit@5, average rank per ablation (the paper's in brackets); per action."""
    metrics = (
        ("hit1", "hit@1 %", percent),
        ("hit5", "hit@5 %", percent),
        ("average_rank", "avg rank", number),
    )
    title = f"Substitution: {summary['sets']} sets (paper in brackets)"
    return [
        _overall(title, summary, paper, conditions, metrics),
        _per_action(summary, conditions, "Substitution: hit@1 % per action", "hit1", percent),
        _per_action(summary, conditions, "Substitution: hit@5 % per action", "hit5", percent),
    ]


def arbitration_tables(summary: Mapping[str, Any], paper, conditions) -> list[TableData]:
    """Per strategy: the preferred option's ranks and % correct (the paper's in brackets)."""
    metrics = (
        ("completion", "ranked %", percent),
        ("average_rank", "avg rank", number),
        ("rank_percent", "rank %", percent),
        ("hit5", "hits@5 %", percent),
        ("correct", "% correct", percent),
    )
    title = f"Arbitration: {summary['sets']} sets (paper in brackets)"
    return [
        _overall(title, summary, paper, conditions, metrics, first="strategy"),
        _per_action(summary, conditions, "Arbitration: % correct per action", "correct", percent),
    ]


TABLES = {
    "construction": construction_tables,
    "substitution": substitution_tables,
    "arbitration": arbitration_tables,
}


def document(
    bench: str,
    *,
    data: Path,
    options: Mapping[str, Any],
    summary: Mapping[str, Any],
    paper: Mapping[str, Any],
    seconds_total: float,
    records: Sequence[Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """The JSON document: the summary, and with ``records`` every set's full ranking."""
    payload: dict[str, Any] = {
        "bench": bench,
        "data": str(data),
        "options": dict(options),
        "seconds": round(seconds_total, 3),
        "paper": paper,
        "summary": summary,
    }
    if records is not None:
        payload["sets"] = list(records)
    return _json_safe(payload)


def write_json(path: Path, payload: Mapping[str, Any]) -> None:
    """Write a document atomically enough: to a temporary name, then renamed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(json.dumps(payload, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    temporary.replace(path)


def _json_safe(value: Any) -> Any:
    """NaN and infinities become null (JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {key: _json_safe(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(item) for item in value]
    return value
