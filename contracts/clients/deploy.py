"""Deploy a Template to the configured algod and remember where it is.

The record (`$MOB_HOME/contracts/deployment.json`, or `$MOB_DEPLOYMENT`) is what every other
command (`mob order`, robot daemons, `mob audit`) reads to find the market. It is keyed by the
chain's genesis hash so a record from another network is never used by mistake.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from algosdk.v2client.algod import AlgodClient
from pydantic import BaseModel

from mob.contracts.clients.client_base import Signer
from mob.contracts.clients.template_client import TemplateClient, TemplateParams
from mob.contracts.errors import ConfigError, NotFoundError

log = logging.getLogger(__name__)

DEPLOYMENT_ENV = "MOB_DEPLOYMENT"


class Deployment(BaseModel):
    app_id: int
    app_address: str
    creator: str
    algod_server: str
    genesis_hash: str
    params: TemplateParams


def deployment_path() -> Path:
    if os.environ.get(DEPLOYMENT_ENV):
        return Path(os.environ[DEPLOYMENT_ENV]).expanduser()
    from mob.core.settings import mob_home

    return mob_home() / "contracts" / "deployment.json"


def signer_from_key(key: Path | None) -> Signer:
    """--key FILE, else $MOB_KEY_FILE, else (embedded localnet only) its dispenser."""
    from mob.core.keys import KEY_FILE_ENV, load_key
    from mob.localnet.settings import AlgodSettings

    if key is not None or os.environ.get(KEY_FILE_ENV):
        k = load_key(key)
        return Signer(k.address, k.private_key)
    settings = AlgodSettings()
    if settings.algod_server:
        raise ConfigError(f"key: pass --key FILE (or set {KEY_FILE_ENV}) for ALGOD_SERVER")
    from algosdk import account

    from mob.localnet.funding import dispenser_key

    sk = dispenser_key(settings.localnet_dir)
    return Signer(str(account.address_from_private_key(sk)), sk)


def deploy(key: Path | None = None, params: TemplateParams | None = None) -> Deployment:
    """Create a Template with `params` on the configured algod and record it."""
    from mob.localnet.settings import AlgodSettings, algod_client

    algod = algod_client()
    signer = signer_from_key(key)
    tc = TemplateClient.deploy(algod, signer, params)
    server, _ = AlgodSettings().resolve()
    dep = Deployment(
        app_id=tc.app_id,
        app_address=tc.address,
        creator=signer.address,
        algod_server=server,
        genesis_hash=str(algod.suggested_params().gh),
        params=tc.params(),
    )
    path = deployment_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(dep.model_dump_json(indent=2))
    tmp.replace(path)  # atomic: a crash never leaves half a record
    log.info("recorded Template %d in %s", tc.app_id, path)
    return dep


def load_deployment(genesis_hash: str | None = None) -> Deployment:
    """The recorded deployment; refuses one made on another chain when `genesis_hash` given."""
    path = deployment_path()
    if not path.exists():
        raise NotFoundError(f"no Template deployed yet ({path} missing): run `mob deploy`")
    dep = Deployment.model_validate(json.loads(path.read_text()))
    if genesis_hash is not None and dep.genesis_hash != genesis_hash:
        raise NotFoundError(
            f"deployment in {path} is for genesis {dep.genesis_hash}, not {genesis_hash}"
        )
    return dep


def deployed_app_id(algod: AlgodClient) -> int:
    """The Template recorded by `mob deploy` for the chain `algod` serves (by genesis hash)."""
    return load_deployment(str(algod.suggested_params().gh)).app_id
