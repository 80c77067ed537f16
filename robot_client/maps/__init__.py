"""Maps: the artefact, ARC-3 metadata, publishing to IPFS + minting, verification, resale."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "Arc3Metadata": "mob.robot_client.maps.arc3",
    "MapArtifact": "mob.robot_client.maps.artifact",
    "MapRequest": "mob.robot_client.maps.artifact",
    "MintOptions": "mob.robot_client.maps.publish",
    "PublishJournal": "mob.robot_client.maps.publish_journal",
    "PublishResult": "mob.robot_client.maps.publish",
    "VerifyReport": "mob.robot_client.maps.verify",
    "build_map": "mob.robot_client.maps.artifact",
    "buy": "mob.robot_client.maps.resale",
    "delist": "mob.robot_client.maps.resale",
    "listings": "mob.robot_client.maps.resale",
    "metadata_hash": "mob.robot_client.maps.arc3",
    "parse_metadata": "mob.robot_client.maps.arc3",
    "publish_map": "mob.robot_client.maps.publish",
    "sell": "mob.robot_client.maps.resale",
    "verify_asset": "mob.robot_client.maps.verify",
    "verify_delivered": "mob.robot_client.maps.verify",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
