"""Deterministic genesis accounts: the same seed always gives the same keys and balances."""

from __future__ import annotations

import base64
import hashlib
from dataclasses import dataclass

from algosdk import encoding, mnemonic
from nacl.signing import SigningKey

GENESIS_ACCOUNTS = 8
GENESIS_BALANCE = 10_000_000 * 1_000_000  # 10 M Algo each; the dispenser is account 0


@dataclass(frozen=True)
class GenesisAccount:
    """A funded account whose key is derived from the localnet seed."""

    index: int
    address: str
    private_key: str  # algosdk's base64 form (seed || public key)
    balance: int

    @property
    def mnemonic(self) -> str:
        return str(mnemonic.from_private_key(self.private_key))

    @property
    def public_key(self) -> bytes:
        return bytes(encoding.decode_address(self.address))


def derive_account(seed: str, index: int, balance: int = GENESIS_BALANCE) -> GenesisAccount:
    """Key `index` of `seed`: ed25519 seed = SHA-512/256("mob-localnet" | seed | index)."""
    digest = hashlib.new("sha512_256", f"mob-localnet|{seed}|{index}".encode()).digest()
    signing = SigningKey(digest)
    public = bytes(signing.verify_key)
    private_key = base64.b64encode(digest + public).decode()
    return GenesisAccount(
        index=index,
        address=str(encoding.encode_address(public)),
        private_key=private_key,
        balance=balance,
    )


def genesis_accounts(seed: str, count: int = GENESIS_ACCOUNTS) -> list[GenesisAccount]:
    """The funded accounts of a localnet created with `seed` (index 0 is the dispenser)."""
    return [derive_account(seed, i) for i in range(count)]
