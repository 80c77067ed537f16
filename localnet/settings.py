"""Where things live and how to reach algod: flags first, then environment, then defaults."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from mob.core.settings import mob_home

DEFAULT_PORT = 4001


def default_localnet_dir() -> Path:
    return mob_home() / "localnet"


class AlgodSettings(BaseSettings):
    """Connection to an algod. Unset ALGOD_SERVER means: the embedded localnet in `data_dir`."""

    model_config = SettingsConfigDict(env_prefix="", extra="ignore")

    algod_server: str | None = Field(default=None, alias="ALGOD_SERVER")
    algod_port: int | None = Field(default=None, alias="ALGOD_PORT")
    algod_token: str | None = Field(default=None, alias="ALGOD_TOKEN")
    localnet_dir: Path = Field(default_factory=default_localnet_dir, alias="MOB_LOCALNET_DIR")

    @field_validator("algod_server")
    @classmethod
    def _an_http_url(cls, v: str | None) -> str | None:
        from urllib.parse import urlparse

        if v:
            u = urlparse(v)
            if u.scheme not in ("http", "https") or not u.hostname:
                raise ValueError(f"{v!r} is not an http(s)://HOST[:PORT] URL")
        return v

    def resolve(self) -> tuple[str, str]:
        """(server URL, token): ALGOD_SERVER (with ALGOD_PORT, as AlgoKit combines them) and
        ALGOD_TOKEN if set, else the running localnet."""
        if self.algod_server:
            server = self.algod_server
            if self.algod_port:
                from urllib.parse import urlparse

                parsed = urlparse(server)
                server = parsed._replace(netloc=f"{parsed.hostname}:{self.algod_port}").geturl()
            return server, self.algod_token or ""
        from mob.localnet.process import read_status

        st = read_status(self.localnet_dir)
        if not st.running:
            from mob.localnet.errors import NodeStateError

            raise NodeStateError(
                f"no algod configured: ALGOD_SERVER is unset and no localnet runs in "
                f"{self.localnet_dir} (start one with `mob localnet start`)"
            )
        return st.algod_server, st.token


def algod_client(settings: AlgodSettings | None = None):  # type: ignore[no-untyped-def]
    """An `AlgodClient` for the configured algod (see `AlgodSettings`)."""
    from algosdk.v2client.algod import AlgodClient

    server, token = (settings or AlgodSettings()).resolve()
    return AlgodClient(token, server)
