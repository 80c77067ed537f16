"""Signing keys: the one `Signer` type, read from files holding a 25-word Algorand mnemonic
(never a secret on the command line)."""

from __future__ import annotations

import logging
import os
import stat
from dataclasses import dataclass
from pathlib import Path

from algosdk import account, mnemonic
from algosdk.atomic_transaction_composer import AccountTransactionSigner, TransactionSigner

from mob.core.errors import KeyFileError

log = logging.getLogger(__name__)
KEY_FILE_ENV = "MOB_KEY_FILE"


@dataclass(frozen=True)
class Signer:
    """An account that signs: address + private key (base64, algosdk's form)."""

    address: str
    private_key: str

    @property
    def signer(self) -> TransactionSigner:
        return AccountTransactionSigner(self.private_key)


def load_key(path: Path | str | None) -> Signer:
    """Read the mnemonic in `path` (or $MOB_KEY_FILE when `path` is None)."""
    if path is None:
        env = os.environ.get(KEY_FILE_ENV)
        if not env:
            raise KeyFileError(f"no key given: pass --key FILE or set {KEY_FILE_ENV}")
        path = env
    p = Path(path).expanduser()
    try:
        words = " ".join(p.read_text().split())
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise KeyFileError(f"key file {p} does not exist") from None
    except UnicodeDecodeError:
        raise KeyFileError(f"key file {p}: not text (expected a 25-word mnemonic)") from None
    except OSError as exc:
        raise KeyFileError(f"key file {p}: {exc.strerror}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        # it spends the account's money: say so, once per load (`write_key` makes 0600 files)
        log.warning("key file %s is readable by others (mode %o): chmod 600 %s", p, mode & 0o777, p)
    if len(words.split()) != 25:
        raise KeyFileError(f"key file {p}: expected a 25-word Algorand mnemonic")
    try:
        sk = str(mnemonic.to_private_key(words))  # type: ignore[no-untyped-call]
    except Exception:
        raise KeyFileError(
            f"key file {p}: not a valid Algorand mnemonic (bad word or checksum)"
        ) from None
    return Signer(address=str(account.address_from_private_key(sk)), private_key=sk)  # type: ignore[no-untyped-call]


def write_key(path: Path, private_key: str) -> Path:
    """Write `private_key` as a mnemonic readable by its owner only."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, stat.S_IRUSR | stat.S_IWUSR)
    with os.fdopen(fd, "w") as f:
        f.write(str(mnemonic.from_private_key(private_key)) + "\n")  # type: ignore[no-untyped-call]
    return path
