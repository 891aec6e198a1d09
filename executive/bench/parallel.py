"""Run a benchmark's sets over all cores, with a progress bar, resumable.

Each set is evaluated by its bench module's ``evaluate(state, bench_set)`` in a
worker process. Workers are started with the "spawn" method (torch and ``fork`` can
deadlock) and use one torch thread each; every worker holds a :class:`WorkerState`:
the dataset, the loaded models and an ESF cache, so each object's ESF is computed
once per worker.

Every finished set is appended at once to a JSONL checkpoint: the first line is a
header saying which run it belongs to (bench, dataset fingerprint, seeds, material
mode), each further line one set's record. Rerunning with the same checkpoint skips
the sets already in it; a checkpoint of another run is refused.
"""

from __future__ import annotations

import argparse
import importlib
import json
import multiprocessing
import os
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from executive.bench.recorded import BenchSet, RecordedDataset
from executive.output import Output
from scorers.errors import ConfigError, InputError
from scorers.ranking import ScoringModels

CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class BenchOptions:
    """What a run's results depend on besides the dataset."""

    bench: str
    seed: int = 0
    esf_seed: int = 0
    material: str = "shipped"

    def header(self, dataset: RecordedDataset) -> dict[str, Any]:
        """The checkpoint's first line."""
        return {"checkpoint": CHECKPOINT_VERSION, "dataset": dataset.fingerprint, **asdict(self)}


@dataclass
class WorkerState:
    """What one worker keeps between sets: data, models, ESF of objects already seen."""

    dataset: RecordedDataset
    models: ScoringModels
    options: BenchOptions
    esf_cache: dict[str, np.ndarray] = field(default_factory=dict)

    def features(self, names: Sequence[str]) -> tuple[dict[str, np.ndarray], float]:
        """ESF of the named objects (cached) and the seconds spent computing new ones."""
        start = time.perf_counter()
        for name in names:
            if name not in self.esf_cache:
                self.esf_cache[name] = self.models.features(self.dataset.objects[name].points)
        return {name: self.esf_cache[name] for name in names}, time.perf_counter() - start

    def rng(self, bench_set: BenchSet) -> np.random.Generator:
        """A generator of the set's own (the same whichever worker runs it)."""
        return np.random.default_rng([self.options.seed, zlib.crc32(bench_set.id.encode())])


def load_models(
    esf_seed: int,
    material_table: Mapping[bytes, Mapping[str, float]] | None,
    material: str = "shipped",
):
    """The shipped models (the simulator's material model for ``material="sim"``);
    phi_mat from held-out models where ``material_table`` has it."""
    from scorers.nets import configure_torch

    configure_torch(1)
    models = ScoringModels.load(esf_seed=esf_seed, material="sim" if material == "sim" else "real")
    if material_table:
        from executive.bench.holdout import HeldOutMaterial

        models.material = HeldOutMaterial(models.material, material_table)
    return models


def bench_module(name: str):
    """The module of a bench by name (``executive.bench.construction`` ...)."""
    return importlib.import_module(f"executive.bench.{name}")


# --- the checkpoint ------------------------------------------------------------------


def read_checkpoint(path: Path | None, header: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Records already in the checkpoint, by set id (none if it does not exist yet)."""
    if path is None or not path.exists():
        return {}
    lines = path.read_text(encoding="utf-8").splitlines()
    if not lines:
        return {}
    try:
        stored = json.loads(lines[0])
    except json.JSONDecodeError:
        raise InputError(f"{path}: line 1 is not a checkpoint header") from None
    if stored != header:
        differences = sorted(k for k in set(stored) | set(header) if stored.get(k) != header.get(k))
        raise ConfigError(
            f"{path}: a checkpoint of another run (differs in {', '.join(differences)}); "
            "delete it or give another --resume FILE"
        )
    # A partial last line (a run killed mid-write) is left out: that set is redone.
    return {record["id"]: record for record in parse_jsonl(lines[1:], path=path, first=2)}


class Checkpoint:
    """Appends one JSON line per finished set (flushed, so a kill loses at most one)."""

    def __init__(self, path: Path | None, header: dict[str, Any]) -> None:
        self.path = path
        self.handle = None
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        fresh = not path.exists() or path.stat().st_size == 0
        if not fresh:
            drop_partial_line(path)
        self.handle = open(path, "a", encoding="utf-8")  # noqa: SIM115 - closed in close()
        if fresh:
            self.write(header)

    def write(self, record: dict[str, Any]) -> None:
        if self.handle is not None:
            self.handle.write(json.dumps(record, allow_nan=False) + "\n")
            self.handle.flush()

    def close(self) -> None:
        if self.handle is not None:
            self.handle.close()
            self.handle = None


def drop_partial_line(path: Path) -> None:
    """Cut a partial last line (a run killed mid-write) off a JSONL file."""
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        path.write_bytes(raw[: raw.rfind(b"\n") + 1])


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """Every line of a JSONL file (see :func:`parse_jsonl`)."""
    return parse_jsonl(path.read_text(encoding="utf-8").splitlines(), path=path)


def parse_jsonl(lines: Sequence[str], *, path: Path, first: int = 1) -> list[dict[str, Any]]:
    """``lines`` (line ``first`` onwards of ``path``) parsed; a partial last line (a run
    killed mid-write) is left out, any other bad line is an InputError naming it."""
    records = []
    for number, line in enumerate(lines, first):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            if number == first + len(lines) - 1:
                break
            raise InputError(f"{path}: line {number} is not valid JSON") from None
    return records


# --- running the sets ----------------------------------------------------------------

_STATE: WorkerState | None = None


def _init_worker(
    dataset: RecordedDataset,
    options: BenchOptions,
    material_table: Mapping[bytes, Mapping[str, float]] | None,
) -> None:
    global _STATE
    models = load_models(options.esf_seed, material_table, options.material)
    _STATE = WorkerState(dataset, models, options)


def _evaluate(bench_set: BenchSet) -> dict[str, Any]:
    if _STATE is None:  # pragma: no cover - only if the initializer failed
        raise RuntimeError("worker not initialised")
    return bench_module(_STATE.options.bench).evaluate(_STATE, bench_set)


def run_sets(
    dataset: RecordedDataset,
    sets: Sequence[BenchSet],
    options: BenchOptions,
    *,
    out: Output,
    workers: int,
    checkpoint: Path | None = None,
    material_table: Mapping[bytes, Mapping[str, float]] | None = None,
) -> list[dict[str, Any]]:
    """Every set's record, in the sets' order; sets in ``checkpoint`` are not redone."""
    header = options.header(dataset)
    done = read_checkpoint(checkpoint, header)
    wanted = {bench_set.id for bench_set in sets}
    pending = [bench_set for bench_set in sets if bench_set.id not in done]
    if done:
        out.info(f"{checkpoint}: {len(wanted & set(done))} of {len(sets)} sets already done")
    writer = Checkpoint(checkpoint, header)
    try:
        for record in out.track(
            _records(dataset, pending, options, workers, material_table),
            total=len(pending),
            label=f"{options.bench} sets",
        ):
            writer.write(record)
            done[record["id"]] = record
    finally:
        writer.close()
    return [done[bench_set.id] for bench_set in sets]


def _records(
    dataset: RecordedDataset,
    pending: Sequence[BenchSet],
    options: BenchOptions,
    workers: int,
    material_table: Mapping[bytes, Mapping[str, float]] | None,
) -> Iterator[dict[str, Any]]:
    return in_workers(
        _evaluate,
        pending,
        workers=workers,
        initializer=_init_worker,
        initargs=(dataset, options, material_table),
    )


def in_workers(
    function: Callable[[Any], Any],
    items: Sequence[Any],
    *,
    workers: int,
    initializer: Callable[..., None],
    initargs: tuple = (),
) -> Iterator[Any]:
    """``function(item)`` for every item, as each finishes.

    One worker (or one item): in this process, after ``initializer(*initargs)``. More: a
    pool of "spawn" worker processes (torch and ``fork`` can deadlock), each initialised
    the same way.
    """
    if not items:
        return
    workers = max(1, min(workers, len(items)))
    if workers == 1:
        initializer(*initargs)
        for item in items:
            yield function(item)
        return
    context = multiprocessing.get_context("spawn")
    with context.Pool(workers, initializer=initializer, initargs=initargs) as pool:
        yield from pool.imap_unordered(function, items)


def checkpoint_path(resume: Path | None, json_path: Path | None) -> tuple[Path | None, bool]:
    """(checkpoint, whether it is the default one beside --json FILE, removed when done)."""
    if resume is not None:
        return resume, False
    if json_path is not None:
        return json_path.with_name(json_path.stem + ".partial.jsonl"), True
    return None, False


#: ``--json`` without a FILE: the summary goes to stdout.
STDOUT = "-"


def add_run_flags(parser: argparse.ArgumentParser, *, items: str, plot: str) -> None:
    """The flags every bench shares: --json [FILE], --plot, --workers, --resume.

    ``items`` names what a run is made of ("set", "scene"); ``plot`` is the default plot's
    file name.
    """
    parser.add_argument(
        "--json",
        dest="json_file",
        nargs="?",
        const=STDOUT,
        metavar="FILE",
        help=f"write every {items}'s details and the summary to FILE (no FILE: the "
        "summary as JSON on stdout)",
    )
    parser.add_argument(
        "--plot",
        type=Path,
        metavar="FILE.png",
        help=f"the plot (default: {plot} beside --json FILE, else here)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="worker processes (default: all cores)",
    )
    parser.add_argument(
        "--resume",
        type=Path,
        metavar="FILE",
        help=f"checkpoint (JSONL): {items}s already in it are not redone (default: "
        "FILE.partial.jsonl beside --json FILE, removed once the JSON is written)",
    )


def json_target(json_file: str | None) -> Path | None:
    """The --json FILE, or None (no --json, or the summary to stdout)."""
    return None if json_file in (None, STDOUT) else Path(json_file)
