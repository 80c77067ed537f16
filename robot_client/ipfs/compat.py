"""`ipfshttpclient` (the Python IPFS client the project's brief names) against mob's nodes.

mob's own `IpfsClient` is what the robots and the customer use: it passes every `add`
parameter that decides a CID explicitly, bounds every wait and raises typed errors, none of
which `ipfshttpclient` 0.7 does. `ipfshttpclient` stays the way third-party Python tools reach
the same node (a scientist's notebook fetching a map by its CID), and a test pins that it
publishes and fetches maps with the same CIDs mob computes locally.

`ipfshttpclient.connect()` refuses every daemon outside 0.4.23..0.8 by version string (js-ipfs
reports 0.18.1, Kubo 0.2x); the RPC calls it makes are the ones every Kubo-compatible node
serves, so `client()` builds an `ipfshttpclient.Client` directly, without that check.
"""

from __future__ import annotations

from typing import Any

from mob.robot_client.ipfs.client import normalise_api, resolve_api
from mob.robot_client.ipfs.unixfs import AddParams


def multiaddr(api: str | None = None) -> str:
    """The node's RPC endpoint as the multiaddr `ipfshttpclient` wants (`/ip4/../tcp/../http`)."""
    url = normalise_api(resolve_api(api))
    scheme, _, hostport = url.partition("://")
    host, _, port = hostport.partition(":")
    proto = "dns" if not host.replace(".", "").isdigit() else "ip4"
    return f"/{proto}/{host}/tcp/{port or ('443' if scheme == 'https' else '80')}/{scheme}"


def client(api: str | None = None) -> Any:
    """An `ipfshttpclient.Client` on the node mob uses (`IPFS_API` or the embedded node)."""
    import ipfshttpclient

    return ipfshttpclient.Client(multiaddr(api))


def add_kwargs(params: AddParams | None = None) -> dict[str, Any]:
    """`ipfshttpclient` keyword arguments for `add` that give mob's CIDs (`AddParams`)."""
    p = params or AddParams()
    return {"cid_version": p.cid_version, "raw_leaves": p.raw_leaves, "chunker": p.chunker}
