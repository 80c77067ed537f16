"""What a connectivity controller waits for: the contract between it and `world_kernel`.

A controller's `watch()` (called right after its `on_step`) describes the conditions under
which its next `on_step`s would change nothing but a few remembered positions; the kernel
steps the world on its own while they hold. Kept apart from the compiled kernel so that the
controllers import no compiler.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

AHEAD_M = 1.0
"""BP+'s look-ahead: how far along its path R_o checks it would still be linked."""
AHEAD_FRESH_S = 0.45
"""How long a look-ahead answer stands on the same path vertex (R_o covers 0.45 m)."""


@dataclass
class Watch:
    """When the controller next needs its `on_step`; the kernel stops at the first of these.

    wake_t: sim time of its next timer (a message due, a control period, a fail-safe).
    reach / moving: stop when a node's reachability / a robot's motion changes.
    goal: stop when R_o comes within `goal_tol_m` of this point.
    last_connected: robots whose skipped `on_step` would set their last connected position
    to where they are (BackPropagation's tick), and the (n_robots, 2) array to write it to.
    """

    wake_t: float = math.inf
    reach: bool = False
    moving: bool = False
    goal: tuple[float, float] | None = None
    goal_tol_m: float = 0.0
    last_connected_mask: NDArray[np.bool_] | None = None
    moving_mask: NDArray[np.bool_] | None = None
    """Which robots' motion to watch with `moving` (default: all)."""
    reach_mask: NDArray[np.bool_] | None = None
    """Which nodes' reachability to watch with `reach` (default: all)."""
    last_connected: NDArray[np.float64] | None = None
    slow_bps: float | None = None
    """Stop when R_o's widest-route capacity crosses this rate (bit/s) either way."""
    ahead: NDArray[np.float64] | None = None
    """BP+'s gate reads R_o's look-ahead: [answered at t, target x, target y, answer]; the
    kernel refreshes it as `_ahead_linked` would (in place) and stops when the answer
    changes."""
    on_skipped: Callable[[], None] | None = None
    """Called after the kernel returns (it may have written `last_connected`)."""
