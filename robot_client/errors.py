"""Errors raised by the `robot_client` package: one base class, leaves mix in stdlib types."""

from __future__ import annotations

from mob.core.errors import MobError


class RobotClientError(MobError):
    """Base class of every error the `robot_client` package raises on purpose."""


# --- maps and map NFTs (map_artifact, arc3, nft_publish, nft_verify); IPFS errors live in
# mob.robot_client.ipfs.errors ---------------------------------------------------------------


class MapArtifactError(RobotClientError, ValueError):
    """A map artefact cannot be built or read (the message names the field)."""


class Arc3Error(RobotClientError, ValueError):
    """ARC-3 metadata is malformed, oversized or not canonical."""


class NftError(RobotClientError, ValueError):
    """An asset is missing, is not a mob map NFT, or its parameters are wrong."""


class PublishError(RobotClientError, RuntimeError):
    """Publishing (pin + mint) failed; the journal records how far it got."""


class SigningKeyError(RobotClientError, ValueError):
    """No usable signing key (`--key FILE` or `MOB_KEY_FILE` with a 25-word mnemonic)."""


# --- mesh transport (mob.robot_client.mesh.transport) ---------------------------------------------


class TransportError(RobotClientError, RuntimeError):
    """The Zenoh session could not be opened or used."""


class MessageRejected(RobotClientError, ValueError):
    """A mesh message failed validation (size, schema, signature, replay); it is dropped."""


class JournalError(RobotClientError, RuntimeError):
    """The crash-safe journal is unreadable or an intent conflicts with a recorded one."""


class AuditError(RobotClientError, RuntimeError):
    """The audit index cannot follow the chain or answer a query."""


# --- robot daemons, client orders and the market demo (mob.robot_client.robot, client_order) --


class DaemonError(RobotClientError, RuntimeError):
    """A robot daemon cannot start or act (bad config, market not found, chain refused)."""


class OrderError(RobotClientError, ValueError):
    """A client order is invalid or its procurement cannot continue (the message names it)."""


class DemoError(RobotClientError, RuntimeError):
    """The market demo could not bring a component up or a step did not finish in time."""


class ResaleError(RobotClientError, ValueError):
    """A resale request that cannot be made (asset not registered / not held / not listed)."""
