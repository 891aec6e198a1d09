"""PLY point clouds: ASCII and binary, with any extra vertex properties.

Written by hand rather than with open3d because open3d silently returns an empty
cloud for a missing or corrupt file, and drops properties it does not know
(PCL writes colour as a packed ``rgb`` float and camera elements after the
vertices). Every failure raises :class:`InputError` naming the file and the reason.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scorers.errors import InputError

# PLY scalar type names (both spellings) -> numpy dtype character.
_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


@dataclass(frozen=True)
class PointCloud:
    """A point cloud read from a PLY file.

    ``points`` holds the finite x, y, z rows as float64; ``properties`` holds every
    vertex property (including x, y, z) for the same kept rows.
    """

    points: np.ndarray
    properties: dict[str, np.ndarray] = field(default_factory=dict)
    path: Path | None = None

    def __len__(self) -> int:
        return int(self.points.shape[0])


@dataclass
class _Element:
    name: str
    count: int
    properties: list[tuple[str, str, str | None]]  # (name, value type, list count type)


@dataclass
class _Header:
    fmt: str
    elements: list[_Element]
    data_offset: int


def _fail(path: Path, reason: str) -> InputError:
    return InputError(f"{path}: {reason}")


def _parse_header(path: Path, raw: bytes) -> _Header:
    if not raw.startswith(b"ply"):
        raise _fail(path, "not a PLY file (missing 'ply' magic line)")
    end = raw.find(b"end_header")
    if end < 0:
        raise _fail(path, "truncated PLY header (no 'end_header')")
    newline = raw.find(b"\n", end)
    data_offset = len(raw) if newline < 0 else newline + 1
    fmt: str | None = None
    elements: list[_Element] = []
    for number, line in enumerate(raw[:end].decode("ascii", "replace").splitlines()[1:], 2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) < 2 or words[1] not in _FORMATS:
                raise _fail(path, f"header line {number}: unknown format {line!r}")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise _fail(path, f"header line {number}: bad element line {line!r}")
            elements.append(_Element(words[1], int(words[2]), []))
        elif words[0] == "property":
            elements[-1].properties.append(_parse_property(path, number, words, elements))
        else:
            raise _fail(path, f"header line {number}: unexpected {line!r}")
    if fmt is None:
        raise _fail(path, "PLY header has no 'format' line")
    return _Header(fmt, elements, data_offset)


def _parse_property(
    path: Path, number: int, words: list[str], elements: list[_Element]
) -> tuple[str, str, str | None]:
    if not elements:
        raise _fail(path, f"header line {number}: property before any element")
    if words[1] == "list":
        if len(words) != 5 or words[2] not in _PLY_TYPES or words[3] not in _PLY_TYPES:
            raise _fail(path, f"header line {number}: bad list property {' '.join(words)!r}")
        return words[4], _PLY_TYPES[words[3]], _PLY_TYPES[words[2]]
    if len(words) != 3 or words[1] not in _PLY_TYPES:
        raise _fail(path, f"header line {number}: bad property {' '.join(words)!r}")
    return words[2], _PLY_TYPES[words[1]], None


def _vertex_element(path: Path, header: _Header) -> tuple[int, _Element]:
    for index, element in enumerate(header.elements):
        if element.name == "vertex":
            names = [p[0] for p in element.properties]
            if not {"x", "y", "z"} <= set(names):
                raise _fail(path, f"vertex element lacks x, y, z (has {', '.join(names)})")
            if any(p[2] is not None for p in element.properties):
                raise _fail(path, "list properties on vertices are not supported")
            return index, element
    raise _fail(path, "no 'vertex' element in the PLY header")


def _read_binary(path: Path, raw: bytes, header: _Header) -> dict[str, np.ndarray]:
    order = _FORMATS[header.fmt]
    index, vertex = _vertex_element(path, header)
    offset = header.data_offset
    for element in header.elements[:index]:
        offset = _skip_binary_element(path, raw, offset, element, order)
    dtype = np.dtype([(name, order + kind) for name, kind, _ in vertex.properties])
    needed = dtype.itemsize * vertex.count
    if len(raw) - offset < needed:
        got = max(0, (len(raw) - offset) // dtype.itemsize)
        raise _fail(path, f"truncated: header declares {vertex.count} vertices, data holds {got}")
    table = np.frombuffer(raw, dtype=dtype, count=vertex.count, offset=offset)
    return {name: table[name].astype(table[name].dtype.newbyteorder("=")) for name in dtype.names}


def _skip_binary_element(
    path: Path, raw: bytes, offset: int, element: _Element, order: str | None
) -> int:
    """Skip an element that precedes the vertices (rare; PCL writes camera after)."""
    for _ in range(element.count):
        for _name, kind, count_kind in element.properties:
            if count_kind is None:
                offset += np.dtype(kind).itemsize
                continue
            count_dtype = np.dtype(f"{order}{count_kind}")
            if offset + count_dtype.itemsize > len(raw):
                raise _fail(path, f"truncated inside element '{element.name}'")
            count = int(np.frombuffer(raw, count_dtype, 1, offset)[0])
            offset += count_dtype.itemsize + count * np.dtype(kind).itemsize
    return offset


def _read_ascii(path: Path, raw: bytes, header: _Header) -> dict[str, np.ndarray]:
    index, vertex = _vertex_element(path, header)
    lines = raw[header.data_offset :].decode("ascii", "replace").splitlines()
    skip = sum(element.count for element in header.elements[:index])
    rows = lines[skip : skip + vertex.count]
    if len(rows) < vertex.count:
        raise _fail(
            path, f"truncated: header declares {vertex.count} vertices, data holds {len(rows)}"
        )
    width = len(vertex.properties)
    try:
        values = np.array([row.split()[:width] for row in rows], dtype=np.float64)
    except ValueError as exc:
        raise _fail(path, f"non-numeric or short vertex row ({exc})") from None
    if values.ndim != 2 or values.shape[1] != width:
        raise _fail(path, f"vertex rows must each hold {width} values")
    return {
        name: values[:, column].astype(kind)
        for column, (name, kind, _) in enumerate(vertex.properties)
    }


def read_ply(path: str | os.PathLike[str]) -> PointCloud:
    """Read a PLY point cloud; raise InputError if it is missing, empty, corrupt or all-NaN."""
    path = Path(path)
    if path.is_dir():
        raise _fail(path, "is a folder, not a PLY file")
    if not path.is_file():
        raise _fail(path, "no such file")
    raw = path.read_bytes()
    if not raw:
        raise _fail(path, "empty file")
    header = _parse_header(path, raw)
    reader = _read_ascii if header.fmt == "ascii" else _read_binary
    _, vertex = _vertex_element(path, header)
    if vertex.count == 0:
        raise _fail(path, "the cloud has no points (element vertex 0)")
    columns = reader(path, raw, header)
    points = np.stack([columns[axis] for axis in "xyz"], axis=1).astype(np.float64)
    if points.shape[0] == 0:
        raise _fail(path, "the cloud has no points")
    finite = np.isfinite(points).all(axis=1)
    if not finite.any():
        raise _fail(path, f"all {points.shape[0]} points are NaN or infinite")
    kept = {name: values[finite] for name, values in columns.items()}
    return PointCloud(points=points[finite], properties=kept, path=path)


def read_points(path: str | os.PathLike[str]) -> np.ndarray:
    """The finite (N, 3) float64 points of a PLY file."""
    return read_ply(path).points


def write_ply(
    path: str | os.PathLike[str],
    points: np.ndarray,
    *,
    properties: dict[str, np.ndarray] | None = None,
    binary: bool = True,
) -> None:
    """Write points (N, 3) and optional extra per-vertex scalar properties as PLY."""
    points = np.asarray(points, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"{path}: points must have shape (N, 3), got {points.shape}")
    columns: dict[str, np.ndarray] = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}
    for name, values in (properties or {}).items():
        values = np.asarray(values)
        if values.shape != (points.shape[0],):
            raise InputError(f"{path}: property {name!r} must have shape ({points.shape[0]},)")
        columns[name] = values
    dtype = np.dtype([(name, "<" + _numpy_kind(values)) for name, values in columns.items()])
    table = np.empty(points.shape[0], dtype=dtype)
    for name, values in columns.items():
        table[name] = values
    fmt = "binary_little_endian" if binary else "ascii"
    lines = ["ply", f"format {fmt} 1.0", f"element vertex {points.shape[0]}"]
    lines += [f"property {_ply_name(dtype[name])} {name}" for name in dtype.names]
    header = ("\n".join([*lines, "end_header"]) + "\n").encode("ascii")
    with open(path, "wb") as handle:
        handle.write(header)
        if binary:
            handle.write(table.tobytes())
        else:
            for row in table:
                handle.write((" ".join(repr(v.item()) for v in row) + "\n").encode("ascii"))


def _numpy_kind(values: np.ndarray) -> str:
    kind = np.dtype(values.dtype)
    if kind == np.float64:
        return "f8"
    if kind.kind == "f":
        return "f4"
    if kind.kind in "iu" and kind.itemsize <= 4:
        return kind.str[1:]
    raise InputError(f"unsupported PLY property dtype {kind}")


def _ply_name(kind: np.dtype) -> str:
    names = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int"}
    names.update({"u4": "uint", "f4": "float", "f8": "double"})
    return names[kind.str[1:]]
