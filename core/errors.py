"""The root of mob's error tree, and the core's own errors.

    MobError                      every error mob raises on purpose
    ├── CoreError                 the core (settings, keys)
    │   ├── ConfigError           (ValueError) a setting or file a user gave is unusable
    │   │   ├── KeyFileError      a key file is missing, unreadable or not a mnemonic
    │   │   ├── KindError         a task kind that is not in the vocabulary
    │   │   └── CorruptFileError  a database the project keeps is damaged
    │   └── InUseError            (RuntimeError) a state directory another process holds
    ├── NotFoundError             (LookupError) something looked up is not there; each
    │                             package's own NotFoundError derives from it
    ├── contracts.errors.ContractsError
    ├── localnet.errors.LocalnetError
    ├── goldberg.errors.GoldbergError
    ├── robot_client.errors.RobotClientError
    └── simulation.errors.SimulationError

Each package keeps one tree below its own base; leaves mix in the stdlib type that fits, so
`except ValueError` still catches bad input.
"""

from __future__ import annotations


class MobError(Exception):
    """Base of every error mob raises on purpose."""


class CoreError(MobError):
    """An error of the core (settings, keys)."""


class ConfigError(CoreError, ValueError):
    """A setting, flag or file a user gave is unusable."""


class InUseError(CoreError, RuntimeError):
    """A state directory is held by another live process (one daemon or order per state)."""


class KeyFileError(ConfigError):
    """A key file is missing, unreadable or does not hold a valid 25-word mnemonic."""


class NotFoundError(MobError, LookupError):
    """Something looked up (an app, a box, an account resource, a txid) is not there."""


class CorruptFileError(ConfigError):
    """A database the project keeps (a journal, an index, a ledger) is not a sound SQLite
    file: named, never silently used (`mob.core.sqlite_check`)."""


class KindError(ConfigError):
    """A task kind that is not in the vocabulary (`mob.core.kinds.TaskKind`)."""
