"""The small core every package may use: settings (where data lives), signing keys, process
and network helpers, the root of the error tree and the task-kind vocabulary.

It imports nothing else of mob, so it sits below every layer (docs/architecture.md). The
signing keys (`mob.core.keys`: `Signer`, `load_key`, `write_key`) are imported from their
module, so that the pure layers that use the kinds do not load algosdk.
"""

from mob.core.errors import (
    ConfigError,
    CoreError,
    KeyFileError,
    KindError,
    MobError,
    NotFoundError,
)
from mob.core.kinds import TASK_KINDS, TaskKind
from mob.core.net import free_port
from mob.core.settings import mob_home

__all__ = [
    "TASK_KINDS",
    "ConfigError",
    "CoreError",
    "KeyFileError",
    "KindError",
    "MobError",
    "NotFoundError",
    "TaskKind",
    "free_port",
    "mob_home",
]
