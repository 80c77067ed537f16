"""Minimal reader of PDS3 image DEMs (the format of LOLA's LDEM / SLDEM tiles).

Supports an attached label (label then raster in one .IMG) or a detached .LBL next to the
.IMG, the sample types LOLA and LROC use (signed/unsigned integers of either byte order,
IEEE/PC reals), SCALING_FACTOR / OFFSET and MISSING_CONSTANT (-> NaN). No projection is read:
the caller gives the resolution (thesis Table 6.1's DEM_resolution) as for any other DEM.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mob.simulation.errors import TerrainError

_KV = re.compile(r"^\s*(\^?[A-Z0-9_:]+)\s*=\s*(.+?)\s*$")
_DTYPES = {
    ("LSB_INTEGER", 8): "i1", ("MSB_INTEGER", 8): "i1",
    ("LSB_INTEGER", 16): "<i2", ("MSB_INTEGER", 16): ">i2",
    ("LSB_INTEGER", 32): "<i4", ("MSB_INTEGER", 32): ">i4",
    ("LSB_UNSIGNED_INTEGER", 8): "u1", ("MSB_UNSIGNED_INTEGER", 8): "u1",
    ("LSB_UNSIGNED_INTEGER", 16): "<u2", ("MSB_UNSIGNED_INTEGER", 16): ">u2",
    ("PC_REAL", 32): "<f4", ("IEEE_REAL", 32): ">f4",
    ("PC_REAL", 64): "<f8", ("IEEE_REAL", 64): ">f8",
}  # fmt: skip


def parse_label(text: str) -> dict[str, str]:
    """KEY = VALUE pairs of a PDS3 label, first occurrence wins (the IMAGE object's keys).

    Units in angle brackets and quotes are stripped: `0.5 <METERS>` -> `0.5`.
    """
    out: dict[str, str] = {}
    for line in text.splitlines():
        if line.strip() == "END":
            break
        m = _KV.match(line)
        if m and m.group(1) not in out:
            out[m.group(1)] = re.sub(r"<[^>]*>", "", m.group(2)).strip().strip('"')
    return out


def _num(label: dict[str, str], key: str, default: float | None = None) -> float:
    if key not in label:
        if default is None:
            raise TerrainError(f"PDS label has no {key}")
        return default
    try:
        return float(label[key])
    except ValueError as exc:
        raise TerrainError(f"PDS label {key} = {label[key]!r} is not a number") from exc


def read_pds3(path: str | Path) -> NDArray[np.float64]:
    """Heights (rows as stored: row 0 is the northern edge) of a PDS3 .IMG or .LBL."""
    p = Path(path)
    if p.suffix.lower() == ".lbl":
        label = parse_label(p.read_text(errors="replace"))
        pointer = label.get("^IMAGE", "")
        m = re.match(r"\(\s*\"?([^\",]+)\"?\s*(?:,\s*(\d+)\s*(<BYTES>)?)?\s*\)", pointer)
        if m is None:
            raise TerrainError(f'{p}: detached label needs ^IMAGE = ("FILE.IMG"[, record])')
        data_file = p.with_name(m.group(1).strip())
        if not data_file.exists():  # archives mix upper and lower case names
            alt = [f for f in p.parent.iterdir() if f.name.lower() == data_file.name.lower()]
            data_file = alt[0] if alt else data_file
        record = int(m.group(2) or 1)
        raw = data_file.read_bytes()
    else:
        raw = p.read_bytes()
        head = raw[:65536].decode("latin-1")
        if "PDS_VERSION_ID" not in head:
            raise TerrainError(f"{p}: no PDS3 label (expected PDS_VERSION_ID at the start)")
        label = parse_label(head)
        pointer = label.get("^IMAGE", "")
        if not pointer.isdigit():
            raise TerrainError(f"{p}: attached label needs ^IMAGE = <record number>")
        record = int(pointer)
    rec_bytes = int(_num(label, "RECORD_BYTES"))
    lines, samples = int(_num(label, "LINES")), int(_num(label, "LINE_SAMPLES"))
    key = (label.get("SAMPLE_TYPE", ""), int(_num(label, "SAMPLE_BITS")))
    if key not in _DTYPES:
        raise TerrainError(f"{p}: unsupported SAMPLE_TYPE/SAMPLE_BITS {key}")
    dtype = np.dtype(_DTYPES[key])
    start = (record - 1) * rec_bytes
    need = lines * samples * dtype.itemsize
    if start + need > len(raw):
        raise TerrainError(f"{p}: raster truncated ({len(raw) - start} of {need} bytes)")
    a = np.frombuffer(raw, dtype=dtype, count=lines * samples, offset=start)
    h = a.reshape(lines, samples).astype(np.float64)
    if "MISSING_CONSTANT" in label:
        h[a.reshape(lines, samples) == _num(label, "MISSING_CONSTANT")] = np.nan
    return h * _num(label, "SCALING_FACTOR", 1.0) + _num(label, "OFFSET", 0.0)
