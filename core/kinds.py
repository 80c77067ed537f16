"""The task-kind vocabulary: one list for the engine, the NFT names, ARC-3 metadata and the
chain (whose code for a kind is its position here, `contracts.constants.TaskKind`)."""

from __future__ import annotations

from enum import StrEnum

from mob.core.errors import KindError


class TaskKind(StrEnum):
    """What the client wants done on the cell (thesis 4.5.3: exploration/imaging/processing,
    plus relay from chapter 6's future work). The order is the on-chain code."""

    MAP = "map"  # exploration / mapping: drive a coverage path over the cell
    IMAGE = "image"  # hyperspectral picture: stay still t_picture seconds
    PROCESS = "process"  # process gathered data on board: stay still t_processing seconds
    RELAY = "relay"  # hold a relay position for a while

    @classmethod
    def parse(cls, value: str) -> TaskKind:
        """A kind from its name or a thesis alias (exploration, mapping, imaging, processing)."""
        aliases = {"exploration": "map", "mapping": "map", "imaging": "image",
                   "processing": "process"}  # fmt: skip
        v = aliases.get(value.lower(), value.lower())
        try:
            return cls(v)
        except ValueError:
            raise KindError(
                f"task kind must be one of {', '.join(k.value for k in cls)} (got {value!r})"
            ) from None

    @property
    def code(self) -> int:
        """The kind's code on chain (its position in this enum)."""
        return list(TaskKind).index(self)

    @classmethod
    def from_code(cls, code: int) -> TaskKind:
        kinds = list(cls)
        if not 0 <= code < len(kinds):
            raise ValueError(f"task kind code must be 0..{len(kinds) - 1} (got {code})")
        return kinds[code]


#: The kinds' names, in code order (NFT unit names, ARC-3 properties).
TASK_KINDS: tuple[str, ...] = tuple(k.value for k in TaskKind)
