"""KMD (Key Management Daemon) v1 REST API beside the embedded algod, as AlgoKit LocalNet has it.

Wallets live in `<data dir>/kmd/wallets/<id>.json`, one file each (mode 0600). A wallet's name and
id are public; its secrets (master derivation key, keys, multisig preimages) are one JSON document
sealed with libsodium's `crypto_secretbox` (XSalsa20-Poly1305, via PyNaCl) under a key derived from
the wallet password with Argon2id (`nacl.pwhash.argon2id`, libsodium's "interactive" limits) and a
random per-wallet salt. A wrong password fails the AEAD check; nothing is stored in the clear. As
in go-algorand's kmd, an unlocked wallet is held in memory behind a handle token
(`<16 hex>.<64 hex>`) that expires after 60 s unless renewed.

`unencrypted-default-wallet` (password "") holds the localnet's funded genesis accounts, like
AlgoKit LocalNet's. Differences from go-algorand's kmd: keys generated with `POST /v1/key` are
derived from the master key by our own rule (SHA-512/256 of "mob-kmd" | MDK | index), so a master
key exported from a real kmd recreates different accounts here; only the `sqlite` driver exists.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import os
import secrets
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import nacl.exceptions
import nacl.pwhash
import nacl.secret
import nacl.utils
from algosdk import encoding
from nacl.signing import SigningKey
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from mob.localnet import httpapi
from mob.localnet.accounts import GenesisAccount
from mob.localnet.errors import BadRequestError, UnauthorizedError
from mob.localnet.evaluator import canonical, pack, unpack
from mob.localnet.httpapi import Request, Routes

TOKEN_HEADER = "X-KMD-API-Token"
DEFAULT_WALLET = "unencrypted-default-wallet"
DRIVER = "sqlite"
DRIVER_VERSION = 1
SESSION_LIFETIME_S = 60  # kmd's default session_lifetime_secs
MAX_NAME_BYTES = 64

# kmd's own error texts (daemon/kmd: api/v1/errors.go, session/auth.go, wallet/driver/sqlite_errors.go)
ERR_DECODE = "could not decode request body"
ERR_DECODE_ADDRESS = "could not decode address"
ERR_DECODE_TX = "could not decode transaction"
ERR_API_TOKEN = "invalid API token"
ERR_WRONG_PASSWORD = "error decrypting. wrong password?"
ERR_WALLET_NOT_FOUND = "wallet not found"
ERR_SAME_NAME = "wallet with same name already exists"
ERR_KEY_NOT_FOUND = "key does not exist in this wallet"
ERR_KEY_EXISTS = "key already exists in wallet"
ERR_MSIG_NOT_FOUND = (
    "multisig information (pks, threshold) for address does not exist in this wallet"
)
ERR_MSIG_WRONG_ADDR = "given multisig preimage hashes to neither Sender nor AuthAddr"
ERR_MSIG_WRONG_KEY = "given key is not a possible signer for this multisig"
ERR_NAME_TOO_LONG = f"wallet name too long, must be <= {MAX_NAME_BYTES} bytes"


class KmdError(BadRequestError):
    """A request kmd refuses with 400 and `{"error": true, "message": ...}`."""


# -- at rest -----------------------------------------------------------------------------------
class KdfParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    alg: str = "argon2id"
    opslimit: int
    memlimit: int
    salt: str  # base64


class WalletFile(BaseModel):
    """What `<id>.json` holds: public metadata and the sealed secrets."""

    model_config = ConfigDict(extra="forbid")

    id: str
    name: str
    driver_name: str = DRIVER
    driver_version: int = DRIVER_VERSION
    kdf: KdfParams
    sealed: str  # base64 of nonce | XSalsa20-Poly1305 ciphertext of WalletSecrets JSON


class MultisigPreimage(BaseModel):
    version: int
    threshold: int
    pks: list[str]  # base64 public keys


class WalletSecrets(BaseModel):
    model_config = ConfigDict(extra="forbid")

    mdk: str  # base64, 32 bytes
    next_index: int = 0
    keys: dict[str, str] = Field(default_factory=dict)  # address -> base64 ed25519 seed
    msigs: dict[str, MultisigPreimage] = Field(default_factory=dict)


def _derive(password: str, kdf: KdfParams) -> bytes:
    return bytes(
        nacl.pwhash.argon2id.kdf(
            nacl.secret.SecretBox.KEY_SIZE,
            password.encode(),
            base64.b64decode(kdf.salt),
            opslimit=kdf.opslimit,
            memlimit=kdf.memlimit,
        )
    )


def _new_kdf() -> KdfParams:
    return KdfParams(
        opslimit=nacl.pwhash.argon2id.OPSLIMIT_INTERACTIVE,
        memlimit=nacl.pwhash.argon2id.MEMLIMIT_INTERACTIVE,
        salt=base64.b64encode(nacl.utils.random(nacl.pwhash.argon2id.SALTBYTES)).decode(),
    )


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


def _address(public_key: bytes) -> str:
    return str(encoding.encode_address(public_key))


def _public_key(seed: bytes) -> bytes:
    return bytes(SigningKey(seed).verify_key)


@dataclass
class _Session:
    secret: str
    expires: float
    wallet_id: str
    key: bytes  # the wallet's derived box key, so writes need no second KDF run


class Kmd:
    """Wallet store and sessions; thread-safe (one lock: kmd traffic is light)."""

    def __init__(
        self,
        root: Path,
        genesis: list[GenesisAccount] | None = None,
        session_lifetime_s: float = SESSION_LIFETIME_S,
    ) -> None:
        self.root = Path(root)
        self.wallet_dir = self.root / "wallets"
        self.wallet_dir.mkdir(parents=True, exist_ok=True)
        os.chmod(self.root, 0o700)
        self.session_lifetime_s = session_lifetime_s
        self._sessions: dict[str, _Session] = {}
        self._lock = threading.RLock()
        if genesis is not None and self._by_name(DEFAULT_WALLET) is None:
            wallet = self.create_wallet(DEFAULT_WALLET, "")
            key = _derive("", self._load(wallet["id"]).kdf)
            sec = self._open(self._load(wallet["id"]), key)
            for acct in genesis:
                seed = base64.b64decode(acct.private_key)[:32]
                sec.keys[acct.address] = _b64(seed)
            self._seal(self._load(wallet["id"]), key, sec)

    # -- files ---------------------------------------------------------------------------------
    def _path(self, wallet_id: str) -> Path:
        if not wallet_id or not all(c in "0123456789abcdef" for c in wallet_id):
            raise KmdError(ERR_WALLET_NOT_FOUND)
        return self.wallet_dir / f"{wallet_id}.json"

    def _load(self, wallet_id: str) -> WalletFile:
        path = self._path(wallet_id)
        try:
            return WalletFile.model_validate_json(path.read_text())
        except FileNotFoundError:
            raise KmdError(ERR_WALLET_NOT_FOUND) from None

    def _wallets(self) -> list[WalletFile]:
        out = []
        for p in sorted(self.wallet_dir.glob("*.json")):
            try:
                out.append(WalletFile.model_validate_json(p.read_text()))
            except (OSError, ValidationError):
                continue  # a damaged or foreign file is not a wallet
        return out

    def _by_name(self, name: str) -> WalletFile | None:
        return next((w for w in self._wallets() if w.name == name), None)

    def _write(self, wf: WalletFile) -> None:
        path = self._path(wf.id)
        tmp = path.with_suffix(".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(wf.model_dump_json())
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)

    @staticmethod
    def _open(wf: WalletFile, key: bytes) -> WalletSecrets:
        try:
            plain = nacl.secret.SecretBox(key).decrypt(base64.b64decode(wf.sealed))
        except nacl.exceptions.CryptoError:
            raise UnauthorizedError(ERR_WRONG_PASSWORD) from None
        return WalletSecrets.model_validate_json(plain)

    def _seal(self, wf: WalletFile, key: bytes, sec: WalletSecrets) -> None:
        box = nacl.secret.SecretBox(key)
        wf.sealed = _b64(bytes(box.encrypt(sec.model_dump_json().encode())))
        self._write(wf)

    # -- wallets -------------------------------------------------------------------------------
    @staticmethod
    def wallet_json(wf: WalletFile) -> dict[str, Any]:
        return {
            "driver_name": wf.driver_name,
            "driver_version": wf.driver_version,
            "id": wf.id,
            "mnemonic_ux": False,
            "name": wf.name,
            "supported_txs": ["pay", "keyreg"],
        }

    def list_wallets(self) -> list[dict[str, Any]]:
        return [self.wallet_json(w) for w in self._wallets()]

    def create_wallet(
        self, name: str, password: str, driver: str = DRIVER, mdk_b64: str | None = None
    ) -> dict[str, Any]:
        if driver not in (DRIVER, ""):
            raise KmdError(f"wallet driver {driver!r} not found")
        with self._lock:
            wallet_id = secrets.token_hex(16)
            name = name or wallet_id
            if len(name.encode()) > MAX_NAME_BYTES:
                raise KmdError(ERR_NAME_TOO_LONG)
            if self._by_name(name) is not None:
                raise KmdError(ERR_SAME_NAME)
            if mdk_b64:
                mdk = _decode_b64(mdk_b64, 32, "master_derivation_key")
            else:
                mdk = nacl.utils.random(32)
            wf = WalletFile(id=wallet_id, name=name, kdf=_new_kdf(), sealed="")
            self._seal(wf, _derive(password, wf.kdf), WalletSecrets(mdk=_b64(mdk)))
            return self.wallet_json(wf)

    def rename_wallet(self, wallet_id: str, password: str, new_name: str) -> dict[str, Any]:
        with self._lock:
            wf = self._load(wallet_id)
            self._open(wf, _derive(password, wf.kdf))  # kmd checks the password
            if len(new_name.encode()) > MAX_NAME_BYTES:
                raise KmdError(ERR_NAME_TOO_LONG)
            other = self._by_name(new_name)
            if other is not None and other.id != wf.id:
                raise KmdError(ERR_SAME_NAME)
            wf.name = new_name
            self._write(wf)
            return self.wallet_json(wf)

    # -- sessions ------------------------------------------------------------------------------
    def init_handle(self, wallet_id: str, password: str) -> str:
        wf = self._load(wallet_id)
        key = _derive(password, wf.kdf)
        self._open(wf, key)  # raises on a wrong password
        handle_id, secret = secrets.token_hex(8), secrets.token_hex(32)
        with self._lock:
            self._expire()
            self._sessions[handle_id] = _Session(
                secret, time.monotonic() + self.session_lifetime_s, wallet_id, key
            )
        return f"{handle_id}.{secret}"

    def _expire(self) -> None:
        now = time.monotonic()
        for hid in [h for h, s in self._sessions.items() if s.expires < now]:
            del self._sessions[hid]

    def _session(self, token: str, renew: bool = False) -> tuple[str, _Session]:
        handle_id, dot, secret = str(token or "").partition(".")
        if not dot:
            raise UnauthorizedError("wrong number of token parts")
        if len(handle_id) != 16 or not _is_hex(handle_id):
            raise UnauthorizedError("invalid wallet handle id")
        if len(secret) != 64 or not _is_hex(secret):
            raise UnauthorizedError("invalid wallet handle secret")
        with self._lock:
            session = self._sessions.get(handle_id)
            if session is None:
                raise UnauthorizedError("handle does not exist")
            if not hmac.compare_digest(session.secret, secret):
                raise UnauthorizedError("invalid token")
            if time.monotonic() > session.expires:
                del self._sessions[handle_id]
                raise UnauthorizedError("handle expired")
            if renew:
                session.expires = time.monotonic() + self.session_lifetime_s
            return handle_id, session

    def release(self, token: str) -> dict[str, Any]:
        """Invalidate a handle; returns kmd's (empty) answer."""
        handle_id, _ = self._session(token)
        with self._lock:
            self._sessions.pop(handle_id, None)
        return {}

    def info(self, token: str, renew: bool = False) -> dict[str, Any]:
        _, session = self._session(token, renew)
        return {
            "wallet": self.wallet_json(self._load(session.wallet_id)),
            "expires_seconds": max(0, int(session.expires - time.monotonic())),
        }

    def _unlocked(
        self, token: str, password: str | None = None
    ) -> tuple[WalletFile, bytes, WalletSecrets]:
        """The session's wallet and secrets; with `password`, also check it (kmd asks for the
        password again for exports, deletions and signatures)."""
        _, session = self._session(token)
        wf = self._load(session.wallet_id)
        if password is not None:
            key = _derive(password, wf.kdf)
            if not hmac.compare_digest(key, session.key):
                raise KmdError(ERR_WRONG_PASSWORD)
        return wf, session.key, self._open(wf, session.key)

    # -- keys ----------------------------------------------------------------------------------
    def export_master_key(self, token: str, password: str) -> str:
        _, _, sec = self._unlocked(token, password)
        return sec.mdk

    def generate_key(self, token: str) -> str:
        with self._lock:
            wf, key, sec = self._unlocked(token)
            mdk = base64.b64decode(sec.mdk)
            while True:
                seed = hashlib.new(
                    "sha512_256", b"mob-kmd" + mdk + sec.next_index.to_bytes(8, "big")
                ).digest()
                sec.next_index += 1
                address = _address(_public_key(seed))
                if address not in sec.keys:
                    break
            sec.keys[address] = _b64(seed)
            self._seal(wf, key, sec)
            return address

    def import_key(self, token: str, private_key_b64: str) -> str:
        raw = _decode_b64(private_key_b64, None, "private_key")
        if len(raw) not in (32, 64):
            raise KmdError("could not decode private key")
        seed = raw[:32]
        address = _address(_public_key(seed))
        if len(raw) == 64 and raw[32:] != _public_key(seed):
            raise KmdError("could not convert secret key to public key")
        with self._lock:
            wf, key, sec = self._unlocked(token)
            if address in sec.keys:
                raise KmdError(ERR_KEY_EXISTS)
            sec.keys[address] = _b64(seed)
            self._seal(wf, key, sec)
        return address

    def export_key(self, token: str, password: str, address: str) -> str:
        _, _, sec = self._unlocked(token, password)
        seed = self._seed(sec, address)
        return _b64(seed + _public_key(seed))

    @staticmethod
    def _seed(sec: WalletSecrets, address: str) -> bytes:
        _check_address(address)
        if address not in sec.keys:
            raise KmdError(ERR_KEY_NOT_FOUND)
        return base64.b64decode(sec.keys[address])

    def delete_key(self, token: str, password: str, address: str) -> dict[str, Any]:
        with self._lock:
            wf, key, sec = self._unlocked(token, password)
            self._seed(sec, address)
            del sec.keys[address]
            self._seal(wf, key, sec)
        return {}

    def list_keys(self, token: str) -> list[str]:
        _, _, sec = self._unlocked(token)
        return list(sec.keys)

    # -- multisig ------------------------------------------------------------------------------
    def import_multisig(self, token: str, version: int, threshold: int, pks: list[str]) -> str:
        raw = [_decode_b64(p, 32, "pks") for p in pks]
        if not raw or not 1 <= threshold <= len(raw) or version != 1:
            raise KmdError("invalid multisig parameters")
        address = _msig_address(version, threshold, raw)
        with self._lock:
            wf, key, sec = self._unlocked(token)
            sec.msigs[address] = MultisigPreimage(
                version=version, threshold=threshold, pks=[_b64(p) for p in raw]
            )
            self._seal(wf, key, sec)
        return address

    def export_multisig(self, token: str, address: str) -> MultisigPreimage:
        _, _, sec = self._unlocked(token)
        _check_address(address)
        if address not in sec.msigs:
            raise KmdError(ERR_MSIG_NOT_FOUND)
        return sec.msigs[address]

    def list_multisig(self, token: str) -> list[str]:
        _, _, sec = self._unlocked(token)
        return list(sec.msigs)

    def delete_multisig(self, token: str, password: str, address: str) -> dict[str, Any]:
        with self._lock:
            wf, key, sec = self._unlocked(token, password)
            _check_address(address)
            if address not in sec.msigs:
                raise KmdError(ERR_MSIG_NOT_FOUND)
            del sec.msigs[address]
            self._seal(wf, key, sec)
        return {}

    # -- signing -------------------------------------------------------------------------------
    def sign_transaction(
        self, token: str, password: str, txn_b64: str, public_key: str | None
    ) -> str:
        _, _, sec = self._unlocked(token, password)
        txn = _decode_txn(txn_b64)
        sender = _as_bytes(txn.get("snd"))
        signer = _decode_key(public_key) if public_key else sender
        seed = self._seed(sec, _address(signer))
        sig = SigningKey(seed).sign(b"TX" + pack(txn)).signature
        stxn: dict[str, Any] = {"sig": sig, "txn": txn}
        if signer != sender:
            stxn["sgnr"] = signer
        return _b64(pack(stxn))

    def sign_program(self, token: str, password: str, address: str, program_b64: str) -> str:
        _, _, sec = self._unlocked(token, password)
        program = _decode_b64(program_b64, None, "data")
        seed = self._seed(sec, address)
        return _b64(SigningKey(seed).sign(b"Program" + program).signature)

    def sign_multisig(
        self,
        token: str,
        password: str,
        message: bytes,
        public_key_b64: str,
        partial: dict[str, Any],
        allowed: set[bytes],
    ) -> str:
        _, _, sec = self._unlocked(token, password)
        pk = _decode_key(public_key_b64)
        msig = _partial_multisig(partial)
        pks = [s["pk"] for s in msig["subsig"]]
        if _msig_raw_address(msig["v"], msig["thr"], pks) not in allowed:
            raise KmdError(ERR_MSIG_WRONG_ADDR)
        if pk not in pks:
            raise KmdError(ERR_MSIG_WRONG_KEY)
        seed = self._seed(sec, _address(pk))
        sig = SigningKey(seed).sign(message).signature
        for sub in msig["subsig"]:
            if sub["pk"] == pk:
                sub["s"] = sig
        return _b64(pack(canonical(msig)))


# -- helpers -----------------------------------------------------------------------------------
def _is_hex(s: str) -> bool:
    return all(c in "0123456789abcdef" for c in s)


def _as_bytes(v: Any) -> bytes:
    if isinstance(v, str):
        return v.encode("utf-8", "surrogateescape")
    return bytes(v or b"")


def _decode_b64(value: Any, size: int | None, field: str) -> bytes:
    try:
        raw = base64.b64decode(str(value), validate=True)
    except (ValueError, TypeError):
        raise KmdError(f"{ERR_DECODE}: {field} is not base64") from None
    if size is not None and len(raw) != size:
        raise KmdError(f"{ERR_DECODE}: {field} must be {size} bytes")
    return raw


def _check_address(address: str) -> None:
    if not encoding.is_valid_address(address):
        raise KmdError(ERR_DECODE_ADDRESS)


def _decode_key(value: str) -> bytes:
    """A public key given as base64 (kmd's encoding) or as an address (what algosdk sends for
    `sign_transaction(..., signing_address)`)."""
    if encoding.is_valid_address(value):
        return bytes(encoding.decode_address(value))
    return _decode_b64(value, 32, "public_key")


def _decode_txn(txn_b64: str) -> dict[str, Any]:
    try:
        txn = unpack(base64.b64decode(txn_b64, validate=True))
    except (ValueError, TypeError, msgpack.UnpackException):
        raise KmdError(ERR_DECODE_TX) from None
    if not isinstance(txn, dict) or "type" not in txn:
        raise KmdError(ERR_DECODE_TX)
    return dict(canonical(txn))


def _msig_raw_address(version: int, threshold: int, pks: list[bytes]) -> bytes:
    data = b"MultisigAddr" + bytes([version, threshold]) + b"".join(pks)
    return hashlib.new("sha512_256", data).digest()


def _msig_address(version: int, threshold: int, pks: list[bytes]) -> str:
    return _address(_msig_raw_address(version, threshold, pks))


def _partial_multisig(partial: Any) -> dict[str, Any]:
    """The partial multisig as algosdk's `Multisig.json_dictify()` sends it (base64 keys)."""
    if not isinstance(partial, dict) or not isinstance(partial.get("subsig"), list):
        raise KmdError(f"{ERR_DECODE}: partial_multisig")
    subs = []
    for s in partial["subsig"]:
        sub: dict[str, Any] = {"pk": _decode_b64(s.get("pk"), 32, "partial_multisig")}
        if s.get("s"):
            sub["s"] = _decode_b64(s["s"], 64, "partial_multisig")
        subs.append(sub)
    return {"subsig": subs, "thr": int(partial.get("thr", 0)), "v": int(partial.get("v", 0))}


# -- HTTP --------------------------------------------------------------------------------------
def _kmd_error(status: int, message: str) -> bytes:
    return json.dumps({"error": True, "message": message}).encode()


def _field(body: dict[str, Any], name: str) -> str:
    value = body.get(name, "")
    if not isinstance(value, str):
        raise KmdError(ERR_DECODE)
    return value


def build_kmd_routes(kmd: Kmd) -> Routes:
    r = Routes()

    def b(q: Request) -> dict[str, Any]:
        try:
            return q.json_body()
        except BadRequestError:
            raise KmdError(ERR_DECODE) from None

    def handle(q: Request) -> str:
        return _field(b(q), "wallet_handle_token")

    def pw(q: Request) -> str:
        return _field(b(q), "wallet_password")

    r.add("GET", "/versions", lambda q: {"versions": ["v1"]})
    r.add("GET", "/swagger.json", lambda q: _swagger(r))
    r.add("GET", "/v1/wallets", lambda q: _omit({"wallets": kmd.list_wallets()}))
    r.add(
        "POST",
        "/v1/wallet",
        lambda q: {
            "wallet": kmd.create_wallet(
                _field(b(q), "wallet_name"),
                pw(q),
                _field(b(q), "wallet_driver_name") or DRIVER,
                b(q).get("master_derivation_key") or None,
            )
        },
    )
    r.add(
        "POST",
        "/v1/wallet/init",
        lambda q: {"wallet_handle_token": kmd.init_handle(_field(b(q), "wallet_id"), pw(q))},
    )
    r.add("POST", "/v1/wallet/release", lambda q: kmd.release(handle(q)))
    r.add("POST", "/v1/wallet/renew", lambda q: {"wallet_handle": kmd.info(handle(q), renew=True)})
    r.add("POST", "/v1/wallet/info", lambda q: {"wallet_handle": kmd.info(handle(q))})
    r.add(
        "POST",
        "/v1/wallet/rename",
        lambda q: {
            "wallet": kmd.rename_wallet(
                _field(b(q), "wallet_id"), pw(q), _field(b(q), "wallet_name")
            )
        },
    )
    r.add(
        "POST",
        "/v1/master-key/export",
        lambda q: {"master_derivation_key": kmd.export_master_key(handle(q), pw(q))},
    )
    r.add("POST", "/v1/key", lambda q: {"address": kmd.generate_key(handle(q))})
    r.add(
        "DELETE",
        "/v1/key",
        lambda q: kmd.delete_key(handle(q), pw(q), _field(b(q), "address")),
    )
    r.add(
        "POST",
        "/v1/key/import",
        lambda q: {"address": kmd.import_key(handle(q), _field(b(q), "private_key"))},
    )
    r.add(
        "POST",
        "/v1/key/export",
        lambda q: {"private_key": kmd.export_key(handle(q), pw(q), _field(b(q), "address"))},
    )
    r.add("POST", "/v1/key/list", lambda q: _omit({"addresses": kmd.list_keys(handle(q))}))
    r.add(
        "POST",
        "/v1/transaction/sign",
        lambda q: {
            "signed_transaction": kmd.sign_transaction(
                handle(q), pw(q), _field(b(q), "transaction"), b(q).get("public_key") or None
            )
        },
    )
    r.add(
        "POST",
        "/v1/program/sign",
        lambda q: {
            "sig": kmd.sign_program(handle(q), pw(q), _field(b(q), "address"), _field(b(q), "data"))
        },
    )
    r.add("POST", "/v1/multisig/list", lambda q: _omit({"addresses": kmd.list_multisig(handle(q))}))
    r.add(
        "POST",
        "/v1/multisig/import",
        lambda q: {
            "address": kmd.import_multisig(
                handle(q),
                int(b(q).get("multisig_version", 0)),
                int(b(q).get("threshold", 0)),
                list(b(q).get("pks") or []),
            )
        },
    )
    r.add("POST", "/v1/multisig/export", lambda q: _export_msig(kmd, handle(q), b(q)))
    r.add(
        "DELETE",
        "/v1/multisig",
        lambda q: kmd.delete_multisig(handle(q), pw(q), _field(b(q), "address")),
    )
    r.add("POST", "/v1/multisig/sign", lambda q: _sign_msig_txn(kmd, handle(q), pw(q), b(q)))
    r.add(
        "POST",
        "/v1/multisig/signprogram",
        lambda q: _sign_msig_program(kmd, handle(q), pw(q), b(q)),
    )
    return r


def _omit(resp: dict[str, Any]) -> dict[str, Any]:
    """kmd's JSON encoder omits empty fields (`omitempty`): no keys reads as `{}`."""
    return {k: v for k, v in resp.items() if v}


def _export_msig(kmd: Kmd, token: str, body: dict[str, Any]) -> dict[str, Any]:
    pre = kmd.export_multisig(token, _field(body, "address"))
    return {"multisig_version": pre.version, "threshold": pre.threshold, "pks": pre.pks}


def _sign_msig_txn(kmd: Kmd, token: str, password: str, body: dict[str, Any]) -> dict[str, Any]:
    txn = _decode_txn(_field(body, "transaction"))
    allowed = {_as_bytes(txn.get("snd"))}
    if body.get("signer"):
        allowed.add(_decode_key(str(body["signer"])))
    sig = kmd.sign_multisig(
        token,
        password,
        b"TX" + pack(txn),
        _field(body, "public_key"),
        body.get("partial_multisig") or {},
        allowed,
    )
    return {"multisig": sig}


def _sign_msig_program(kmd: Kmd, token: str, password: str, body: dict[str, Any]) -> dict[str, Any]:
    address = _field(body, "address")
    _check_address(address)
    program = _decode_b64(_field(body, "data"), None, "data")
    sig = kmd.sign_multisig(
        token,
        password,
        b"Program" + program,
        _field(body, "public_key"),
        body.get("partial_multisig") or {},
        {bytes(encoding.decode_address(address))},
    )
    return {"multisig": sig}


def _swagger(r: Routes) -> dict[str, Any]:
    paths: dict[str, dict[str, Any]] = {}
    for method, pattern in r.patterns():
        paths.setdefault(pattern, {})[method.lower()] = {
            "responses": {"200": {"description": "OK"}}
        }
    return {
        "swagger": "2.0",
        "info": {"title": "KMD REST API (mob embedded localnet)", "version": "0.0.1"},
        "paths": paths,
    }


def kmd_service(kmd: Kmd, token: str) -> httpapi.Service:
    return httpapi.Service(
        build_kmd_routes(kmd),
        token=token,
        token_header=TOKEN_HEADER,
        error_body=_kmd_error,
        unauthorized=ERR_API_TOKEN,
        server_name="mob-localnet-kmd",
    )
