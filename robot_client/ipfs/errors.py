"""Errors of the IPFS layer (node engine, RPC client, DAG builder)."""

from __future__ import annotations

from mob.robot_client.errors import RobotClientError


class IpfsError(RobotClientError):
    """Base class of every IPFS error raised on purpose."""


class IpfsParamError(IpfsError, ValueError):
    """Bad add parameters, CID string or argument (the message names the field)."""


class IpfsUnavailableError(IpfsError, ConnectionError):
    """No IPFS RPC answers at the configured address."""


class IpfsNotFoundError(IpfsError, TimeoutError):
    """The content was not found within the bounded wait (no reachable node has the CID)."""


class IpfsRpcError(IpfsError, RuntimeError):
    """The node answered the RPC with an error."""


class IpfsNodeError(IpfsError, RuntimeError):
    """The embedded node could not be installed, started or stopped."""


class IpfsTooLargeError(IpfsError, ValueError):
    """Content exceeds the documented size limit."""
