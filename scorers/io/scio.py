"""SCiO Lab CSV exports: metadata rows, a header row, a types row, one row per scan.

The layout (see ``../shared/data/README.md``)::

    name, Everyday_Objects_Expanded          <- metadata: "key, value" rows
    num_wavelengths, 331
    wavelengths_start, 740
    wavelengths_resolution, 1
    id,sample_id,...,Object Name,Material,...,spectrum_0 + 740,...,wr_raw_0 + 740,...
    int,unicode,...,float,...                <- column types
    1,6cc5...,...,styrofoam_cup,foam,...,0.8306,...

Exports differ: the object column is ``Object``, ``Object Name`` or ``Object_name``;
``Material`` may be absent; cells may carry trailing spaces. Every scan of every
object is kept.
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scorers.errors import InputError

N_WAVELENGTHS = 331
WAVELENGTH_START_NM = 740.0
OBJECT_COLUMNS = ("Object", "Object Name", "Object_name")
_SPECTRUM_COLUMN = re.compile(r"^spectrum_(\d+)(\s*\+\s*\d+)?$")
#: Reflectance values a SCiO spectrum may hold in an export: a working SCiO reports
#: about 0-1.5 (the serial driver rejects scans outside -0.05..2); anything outside
#: this wider band is a broken reading, and overflows the material networks.
PLAUSIBLE_REFLECTANCE = (-1.0, 10.0)
_TYPE_NAMES = {"int", "unicode", "datetime", "float", "str", "nonetype", "gps", "bool", ""}


@dataclass(frozen=True)
class ScioScan:
    """One scan: the reflectance spectrum and the row's other attributes."""

    object_name: str
    material: str | None
    spectrum: np.ndarray = field(repr=False)
    row: int = 0
    attributes: dict[str, str] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class ScioExport:
    """Every scan of a SCiO Lab export, with its wavelengths and metadata."""

    path: Path
    wavelengths: np.ndarray = field(repr=False)
    metadata: dict[str, str] = field(repr=False)
    scans: list[ScioScan] = field(repr=False)

    def by_object(self) -> dict[str, list[ScioScan]]:
        """Scans grouped by object name, in file order."""
        groups: dict[str, list[ScioScan]] = defaultdict(list)
        for scan in self.scans:
            groups[scan.object_name].append(scan)
        return dict(groups)

    def spectra(self) -> np.ndarray:
        """All spectra as an (n_scans, 331) array."""
        return np.stack([scan.spectrum for scan in self.scans])


def _is_header(cells: list[str]) -> bool:
    return any(_SPECTRUM_COLUMN.match(cell) for cell in cells)


def _is_types_row(cells: list[str]) -> bool:
    return all(cell.lower() in _TYPE_NAMES for cell in cells)


def _wavelengths(path: Path, metadata: dict[str, str]) -> np.ndarray:
    try:
        count = int(float(metadata.get("num_wavelengths", N_WAVELENGTHS)))
        start = float(metadata.get("wavelengths_start", WAVELENGTH_START_NM))
        step = float(metadata.get("wavelengths_resolution", 1))
    except ValueError as exc:
        raise InputError(f"{path}: bad wavelength metadata ({exc})") from None
    if count != N_WAVELENGTHS:
        raise InputError(
            f"{path}: num_wavelengths is {count}, expected {N_WAVELENGTHS} (740-1070 nm)"
        )
    return start + step * np.arange(count, dtype=np.float64)


def _spectrum_columns(path: Path, header: list[str], line: int) -> list[int]:
    found = {}
    for column, name in enumerate(header):
        match = _SPECTRUM_COLUMN.match(name)
        if match:
            found[int(match.group(1))] = column
    if not found:
        raise InputError(f"{path}: line {line}: no spectrum_* columns in the header")
    if sorted(found) != list(range(N_WAVELENGTHS)):
        raise InputError(
            f"{path}: line {line}: header has {len(found)} spectrum columns "
            f"(indices {min(found)}..{max(found)}), expected {N_WAVELENGTHS} (0..330)"
        )
    return [found[index] for index in range(N_WAVELENGTHS)]


def _object_column(path: Path, header: list[str], line: int) -> int:
    for name in OBJECT_COLUMNS:
        if name in header:
            return header.index(name)
    raise InputError(
        f"{path}: line {line}: no object column (expected one of {', '.join(OBJECT_COLUMNS)})"
    )


def _parse_spectrum(
    path: Path, cells: list[str], columns: list[int], line: int, header, obj: str = ""
):
    name = f" (object {obj!r})" if obj else ""
    values = np.empty(N_WAVELENGTHS, dtype=np.float64)
    for index, column in enumerate(columns):
        text = cells[column] if column < len(cells) else ""
        try:
            values[index] = float(text)
        except ValueError:
            raise InputError(
                f"{path}: line {line}, column {header[column]!r}: non-numeric value {text!r}"
            ) from None
        if not np.isfinite(values[index]):
            raise InputError(f"{path}: line {line}, column {header[column]!r}: value is {text}")
        low, high = PLAUSIBLE_REFLECTANCE
        if not low <= values[index] <= high:
            raise InputError(
                f"{path}: line {line}{name}, column {header[column]!r}: reflectance {text} "
                f"is implausible (a SCiO spectrum lies within {low:g}..{high:g})"
            )
    if not values.any():
        raise InputError(
            f"{path}: line {line}{name}: the spectrum is all zeros (no light reached the "
            "sensor: scan the object again)"
        )
    return values


def read_scio_csv(path: str | os.PathLike[str]) -> ScioExport:
    """Read every scan of a SCiO Lab CSV export; raise InputError naming row and column."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a SCiO Lab CSV export")
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    rows = _read_rows(path)
    metadata: dict[str, str] = {}
    header_line = next((i for i, row in enumerate(rows) if _is_header(row)), None)
    if header_line is None:
        raise InputError(f"{path}: no header row with spectrum_* columns (not a SCiO Lab export?)")
    for row in rows[:header_line]:
        if row and row[0]:
            metadata[row[0]] = row[1] if len(row) > 1 else ""
    header = rows[header_line]
    columns = _spectrum_columns(path, header, header_line + 1)
    object_column = _object_column(path, header, header_line + 1)
    material_column = header.index("Material") if "Material" in header else None
    spectral = set(columns) | {i for i, name in enumerate(header) if "_raw_" in name}
    scans = []
    for index in range(header_line + 1, len(rows)):
        cells = rows[index]
        if not any(cells) or (index == header_line + 1 and _is_types_row(cells)):
            continue
        scans.append(
            _parse_row(
                path, header, cells, index + 1, columns, spectral, object_column, material_column
            )
        )
    if not scans:
        raise InputError(f"{path}: the export holds no scans")
    return ScioExport(path, _wavelengths(path, metadata), metadata, scans)


def _read_rows(path: Path) -> list[list[str]]:
    """The stripped cells of every CSV row; InputError for a file that is not UTF-8 text."""
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise InputError(
            f"{path}: line {line}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
            f"{exc.start}); save the export as UTF-8 CSV"
        ) from None
    try:
        return [[cell.strip() for cell in row] for row in csv.reader(io.StringIO(text, newline=""))]
    except csv.Error as exc:
        raise InputError(f"{path}: not a readable CSV file ({exc})") from None


def _parse_row(path, header, cells, line, columns, spectral, object_column, material_column):
    name = cells[object_column] if object_column < len(cells) else ""
    if not name:
        raise InputError(f"{path}: line {line}, column {header[object_column]!r}: empty object")
    material = None
    if material_column is not None and material_column < len(cells):
        material = cells[material_column].lower() or None
    attributes = {
        header[i]: cells[i] for i in range(min(len(header), len(cells))) if i not in spectral
    }
    spectrum = _parse_spectrum(path, cells, columns, line, header, name)
    return ScioScan(name, material, spectrum, line, attributes)
