"""Saving and loading learned models: a weights file plus a JSON model card.

A model ``NAME`` is two files in one folder:

- ``NAME.pt``: a ``torch.save`` of a plain dict (tensors, numbers, strings, lists,
  dicts), loaded with ``weights_only=True`` so that loading runs no code.  Floating
  tensors are stored as float16 to keep the shipped package small (a few MB) and
  come back as float32; trainers round their weights the same way *before* computing
  embeddings and metrics (``round_like_storage``), so what is evaluated is what ships.
- ``NAME.json``: the model card: data files with sha256, seed, hyper-parameters,
  validation metrics, and the sha256 of ``NAME.pt`` (checked on load).

``load_model`` caches by (path, size, mtime): the first call reads the files, later
calls are free; a retrained file is picked up.  Any failure to read or verify raises
InputError naming the file.
"""

from __future__ import annotations

import hashlib
import json
import os
from functools import lru_cache
from pathlib import Path
from typing import Any

import torch

from scorers.errors import InputError

MODELS_DIR = Path(__file__).resolve().parent / "models"
CARD_FORMAT = 1
STORAGE_DTYPE = torch.float16


def _to_storage(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        tensor = value.detach().cpu().contiguous()
        return tensor.to(STORAGE_DTYPE) if tensor.is_floating_point() else tensor
    if isinstance(value, dict):
        return {key: _to_storage(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_storage(item) for item in value]
    return value


def _from_storage(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return value.float() if value.is_floating_point() else value
    if isinstance(value, dict):
        return {key: _from_storage(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_from_storage(item) for item in value]
    return value


@torch.no_grad()
def round_like_storage(module: torch.nn.Module) -> torch.nn.Module:
    """Round a module's floating parameters and buffers to the storage precision, in place."""
    for tensor in [*module.parameters(), *module.buffers()]:
        if tensor.is_floating_point():
            tensor.copy_(tensor.to(STORAGE_DTYPE).to(tensor.dtype))
    return module


def model_paths(name: str, directory: str | os.PathLike[str] | None = None) -> tuple[Path, Path]:
    """``(weights, card)`` paths of model ``name`` in ``directory`` (default: shipped)."""
    folder = Path(directory) if directory is not None else MODELS_DIR
    return folder / f"{name}.pt", folder / f"{name}.json"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_model(
    name: str,
    payload: dict[str, Any],
    card: dict[str, Any],
    directory: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Write ``NAME.pt`` and ``NAME.json``; return the card as written."""
    weights_path, card_path = model_paths(name, directory)
    weights_path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(_to_storage(payload), weights_path)
    full_card = {
        "model": name,
        "card_format": CARD_FORMAT,
        **card,
        "weights": {
            "file": weights_path.name,
            "sha256": _sha256(weights_path),
            "bytes": weights_path.stat().st_size,
            "dtype": str(STORAGE_DTYPE).removeprefix("torch."),
        },
        "torch_version": torch.__version__.split("+")[0],
    }
    card_path.write_text(json.dumps(full_card, indent=2, allow_nan=False) + "\n", "utf-8")
    return full_card


def read_card(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a model card; raise InputError naming the file if it is missing or corrupt."""
    path = Path(path)
    try:
        card = json.loads(path.read_text("utf-8"))
    except FileNotFoundError:
        raise InputError(
            f"{path}: model card not found (train it with `executive train`)"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: model card is not readable JSON ({exc})") from None
    if not isinstance(card, dict) or "weights" not in card:
        raise InputError(f"{path}: not a model card (no 'weights' entry)")
    return card


@lru_cache(maxsize=16)
def _load_cached(weights: str, card: str, _stamp: tuple) -> tuple[dict, dict]:
    weights_path, card_path = Path(weights), Path(card)
    card_data = read_card(card_path)
    expected = card_data["weights"].get("sha256")
    if expected and _sha256(weights_path) != expected:
        raise InputError(
            f"{weights_path}: sha256 does not match its model card {card_path.name} "
            "(file changed or corrupt; retrain with `executive train`)"
        )
    try:
        payload = torch.load(weights_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a bad file
        raise InputError(f"{weights_path}: cannot load model weights ({exc})") from None
    if not isinstance(payload, dict):
        raise InputError(f"{weights_path}: expected a dict of weights, got {type(payload)}")
    return _from_storage(payload), card_data


def load_model(
    name: str, directory: str | os.PathLike[str] | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Load ``(payload, card)`` of model ``name``; cached; InputError naming a bad file.

    ``directory`` may also be the path of the ``.pt`` file itself.
    """
    if directory is not None and str(directory).endswith(".pt"):
        weights_path = Path(directory)
        card_path = weights_path.with_suffix(".json")
    else:
        weights_path, card_path = model_paths(name, directory)
    if not weights_path.is_file():
        raise InputError(f"{weights_path}: model weights not found (train with `executive train`)")
    stat = weights_path.stat()
    card_stat = card_path.stat() if card_path.is_file() else None
    stamp = (stat.st_size, stat.st_mtime_ns, card_stat and card_stat.st_mtime_ns)
    return _load_cached(str(weights_path.resolve()), str(card_path.resolve()), stamp)


def clear_cache() -> None:
    """Forget loaded models (tests use it after rewriting a model file)."""
    _load_cached.cache_clear()
