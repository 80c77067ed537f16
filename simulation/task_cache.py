"""Finished experiment runs kept on disk, so a long experiment (`mob sim connectivity --full`:
9 400 runs, hours on two cores) survives an interrupt, a crash or the end of a session and
continues where it stopped.

One file per task, `<key>.npz`, written atomically (temporary file, then rename) by whichever
worker ran it - a local process or a Dask worker on a shared file system. The key is a
sha256 of the task (for the connectivity experiment: its configuration, scenario, run, approach
and fleet) and of the source of the `mob.simulation` package: a result is reused only for the
same task computed by the same code, so a changed simulation never mixes old results with new ones. Files are read with
`allow_pickle=False` and every field validated, so a foreign or torn file is simply run again.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, Generic, TypeVar

import numpy as np

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")


@cache
def code_fingerprint() -> str:
    """sha256 of every source file of `mob.simulation` (sorted by path)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def digest(doc: Any) -> str:
    """A short stable key of a JSON-able document."""
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:32]


def save_npz(path: Path, meta: Any, arrays: dict[str, Any]) -> None:
    """`arrays` and a JSON `meta` document in one `.npz`, written atomically."""
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    np.savez(tmp, meta=np.array(json.dumps(meta)), **arrays)
    os.replace(tmp, path)


def load_npz(path: Path, names: tuple[str, ...]) -> tuple[Any, dict[str, Any]] | None:
    """(meta, arrays) of a file `save_npz` wrote; None if missing or unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["meta"])), {a: np.asarray(z[a]) for a in names}
    except FileNotFoundError:
        return None
    except Exception as exc:  # torn, foreign or older: compute it again
        log.warning("%s: not a usable cached result (%s); computing it again", path, exc)
        return None


@dataclass(frozen=True)
class CachedTask(Generic[T, R]):
    """`fn` through the cache directory `root`: `key(task)` names a task's file, `save` and
    `load` write and read one result (`load` returns None for anything it cannot vouch for).
    Picklable when its functions are module-level: the pool's and Dask's workers call it and
    write the files themselves."""

    fn: Callable[[T], R]
    root: str
    key: Callable[[T], str]
    save: Callable[[Path, R], None]
    load: Callable[[Path, T], R | None]

    def path(self, task: T) -> Path:
        return Path(self.root) / f"{self.key(task)}.npz"

    def __call__(self, task: T) -> R:
        path = self.path(task)
        hit = self.load(path, task)
        if hit is not None:
            return hit
        res = self.fn(task)
        self.save(path, res)
        return res

    def cached(self, tasks: list[T]) -> int:
        """How many of `tasks` are finished already."""
        return sum(1 for t in tasks if self.path(t).is_file())
