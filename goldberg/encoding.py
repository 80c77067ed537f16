"""Stable, reversible names of cells for Algorand Standard Assets (the map NFTs).

* Unit name (<= 8 bytes): the cell as one integer - the count of all cells at coarser
  resolutions, plus base cell x 7^res, plus the resolution digits read in base 7 - written in
  8 base-62 characters (0-9, A-Z, a-z). Every resolution 0..14 fits (res 14 is ~0.4 m on the
  Moon); res 15 needs more than 8 alphanumeric characters and is refused.
* Asset name (<= 32 bytes): ``mob-<kind>-<h3 hex id>``, e.g. ``mob-map-8cf2930f42903ff``.

Both are pure functions of the cell id, so anyone can recompute and check them on chain.
"""

from __future__ import annotations

import re

import h3

from mob.core.kinds import TASK_KINDS
from mob.goldberg.errors import EncodingError
from mob.goldberg.moon_grid import check_cell

ALPHABET = "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"
UNIT_NAME_LEN = 8
MAX_UNIT_RES = 14
ASSET_KINDS = TASK_KINDS
N_BASE_CELLS = 122
_ASSET_RE = re.compile(rf"^mob-({'|'.join(TASK_KINDS)})-([0-9a-f]{{15}})$")


def _offset(res: int) -> int:
    # Number of codes used by all coarser resolutions.
    return sum(N_BASE_CELLS * 7**k for k in range(res))


def _cell_number(cell: str) -> int:
    c = check_cell(cell)
    res = int(h3.get_resolution(c))
    if res > MAX_UNIT_RES:
        raise EncodingError(f"cell {cell}: resolution {res} > {MAX_UNIT_RES} does not fit 8 bytes")
    parts = h3.deconstruct_cell(c)
    base, digits = int(parts[0]), [int(d) for d in parts[1:]]
    n = base
    for d in digits:
        n = n * 7 + d
    return _offset(res) + n


def cell_unit_name(cell: str) -> str:
    """8-character base-62 ASA unit name of a cell (resolution <= 14)."""
    n = _cell_number(cell)
    out = []
    for _ in range(UNIT_NAME_LEN):
        n, r = divmod(n, 62)
        out.append(ALPHABET[r])
    if n:  # pragma: no cover - guarded by MAX_UNIT_RES
        raise EncodingError(f"cell {cell} does not fit {UNIT_NAME_LEN} characters")
    return "".join(reversed(out))


def unit_name_to_cell(unit_name: str) -> str:
    """Inverse of `cell_unit_name`."""
    if len(unit_name) != UNIT_NAME_LEN or any(ch not in ALPHABET for ch in unit_name):
        raise EncodingError(
            f"unit_name {unit_name!r} must be {UNIT_NAME_LEN} characters of 0-9A-Za-z"
        )
    n = 0
    for ch in unit_name:
        n = n * 62 + ALPHABET.index(ch)
    res = 0
    while res <= MAX_UNIT_RES and n >= _offset(res + 1):
        res += 1
    if res > MAX_UNIT_RES:
        raise EncodingError(f"unit_name {unit_name!r} encodes no cell (number too large)")
    n -= _offset(res)
    digits = []
    for _ in range(res):
        n, d = divmod(n, 7)
        digits.append(d)
    digits.reverse()
    try:
        cell = str(h3.construct_cell(n, *digits, res=res))
    except h3.H3BaseException as exc:
        raise EncodingError(f"unit_name {unit_name!r} encodes no valid cell: {exc}") from exc
    if not h3.is_valid_cell(cell):
        raise EncodingError(f"unit_name {unit_name!r} encodes no valid cell")
    return cell


def cell_asset_name(cell: str, kind: str = "map") -> str:
    """ASA asset name ``mob-<kind>-<cell>`` (<= 32 bytes)."""
    if kind not in ASSET_KINDS:
        raise EncodingError(f"kind must be one of {', '.join(ASSET_KINDS)} (got {kind!r})")
    return f"mob-{kind}-{check_cell(cell)}"


def asset_name_to_cell(asset_name: str) -> tuple[str, str]:
    """Inverse of `cell_asset_name`: (cell, kind)."""
    m = _ASSET_RE.match(asset_name)
    if not m or not h3.is_valid_cell(m.group(2)):
        raise EncodingError(f"asset_name {asset_name!r} is not 'mob-<kind>-<h3 cell>'")
    return m.group(2), m.group(1)
