"""Minimal PLY I/O in numpy (binary little-endian or ASCII vertex elements).

Enough for point clouds (x, y, z, red, green, blue) and the standard 3DGS splat
layout that common viewers open; keeps the splat engine free of open3d.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

_TYPES = {
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
    "uchar": "u1",
    "uint8": "u1",
    "char": "i1",
    "int8": "i1",
    "ushort": "u2",
    "uint16": "u2",
    "short": "i2",
    "int16": "i2",
    "uint": "u4",
    "uint32": "u4",
    "int": "i4",
    "int32": "i4",
}


def read_vertices(path: str | Path) -> dict[str, np.ndarray]:
    """The vertex element's properties by name."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header") + len(b"end_header")
    end += 2 if data[end : end + 2] == b"\r\n" else 1
    header = data[:end].decode("ascii").splitlines()
    fmt = next(line.split()[1] for line in header if line.startswith("format"))
    count, props, in_vertex = 0, [], False
    for line in header:
        parts = line.split()
        if parts[:1] == ["element"]:
            in_vertex = parts[1] == "vertex"
            if in_vertex:
                count = int(parts[2])
        elif parts[:1] == ["property"] and in_vertex:
            if parts[1] == "list":
                raise ValueError(f"{path}: list properties in the vertex element are not supported")
            props.append((parts[2], _TYPES[parts[1]]))
    if fmt == "ascii":
        body = np.loadtxt(data[end:].decode("ascii").splitlines()[:count], ndmin=2)
        return {name: body[:, i].astype(t) for i, (name, t) in enumerate(props)}
    if fmt != "binary_little_endian":
        raise ValueError(f"{path}: PLY format {fmt} is not supported")
    arr = np.frombuffer(
        data, dtype=np.dtype([(n, "<" + t) for n, t in props]), count=count, offset=end
    )
    return {name: np.array(arr[name]) for name, _ in props}


def write_vertices(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """Binary little-endian PLY with one vertex property per column (float32 or uint8)."""
    names = list(columns)
    n = len(next(iter(columns.values())))
    dtype = np.dtype([(k, "<u1" if columns[k].dtype == np.uint8 else "<f4") for k in names])
    arr = np.empty(n, dtype=dtype)
    for k in names:
        arr[k] = columns[k]
    kinds = {"|u1": "uchar", "<u1": "uchar", "<f4": "float"}
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property {kinds[dtype[k].str]} {k}" for k in names] + ["end_header"]
    Path(path).write_bytes(("\n".join(header) + "\n").encode("ascii") + arr.tobytes())


def read_points(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) and colours (N, 3) in [0, 1] (grey when the file has none)."""
    v = read_vertices(path)
    xyz = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float32)
    if {"red", "green", "blue"} <= set(v):
        rgb = np.stack([v["red"], v["green"], v["blue"]], axis=1).astype(np.float32)
        rgb = rgb / 255.0 if rgb.max() > 1.0 else rgb
    else:
        rgb = np.full_like(xyz, 0.5)
    return xyz, rgb


def write_points(path: str | Path, xyz: np.ndarray, rgb: np.ndarray) -> None:
    rgb8 = np.clip(np.asarray(rgb) * 255.0, 0, 255).astype(np.uint8)
    write_vertices(
        path,
        {
            "x": xyz[:, 0],
            "y": xyz[:, 1],
            "z": xyz[:, 2],
            "red": rgb8[:, 0],
            "green": rgb8[:, 1],
            "blue": rgb8[:, 2],
        },
    )
