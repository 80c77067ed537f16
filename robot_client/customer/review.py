"""Reviewing a delivery (Algorithm 2, step 5): verify the NFT trustlessly and decide.

`verify_delivery` rebuilds the CIDs locally and checks the metadata hash, the ARC-3 schema and
the spec (`mob.robot_client.maps.verify`); `policy_verdict` is the scripted decision of
`mob order run --auto`. Apart from the run because the decision is the one step that depends
on the client's judgement, not on the chain: the run journals it once, whatever it was.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any

from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.job_client import JobState
from mob.contracts.clients.template_client import TemplateClient
from mob.robot_client.customer.order import OrderRequest
from mob.robot_client.errors import OrderError


class Policy(StrEnum):
    """Acceptance policy of `--auto`."""

    VERIFY = "verify"  # confirm when every verifier check passes, else reject naming them
    ACCEPT = "accept"  # confirm whatever arrives (trusting client)
    REJECT = "reject"  # reject everything (the adversarial client of the fault tests)


def verify_delivery(
    algod: AlgodClient, tc: TemplateClient, ipfs: Any, st: JobState, order: OrderRequest
) -> Any:
    """Verify the delivered NFT against the order: made for this job by the provider, or
    the cell's registered map the provider bought (then the registry must name it)."""
    from mob.robot_client.maps.verify import MapJobSpec, verify_delivered

    if ipfs is None:
        raise OrderError("ipfs_api: verifying a delivered map needs an IPFS node")
    spec = MapJobSpec(
        cell=order.cell,
        kind=order.kind.value,
        metres_per_pixel=order.metres_per_pixel,
        sensors=list(order.sensors),
    )

    def registered() -> int | None:
        p = tc.pioneer(st.cell, st.kind)
        return None if p is None else p.asset

    return verify_delivered(
        st.nft,
        algod=algod,
        ipfs=ipfs,
        spec=spec,
        provider=st.provider,
        job_app_id=st.app_id,
        registered_asset=registered,
    )


def policy_verdict(policy: Policy | None, report: Any) -> tuple[bool, str] | None:
    """(accept?, reason) by `policy` from the verifier's report; None: no policy, ask."""
    if policy is Policy.ACCEPT:
        return True, ""
    if policy is Policy.REJECT:
        return False, "client policy: reject every delivery"
    if policy is Policy.VERIFY:
        ok = bool(report.ok)
        return ok, "" if ok else "verification failed: " + ", ".join(report.failed)
    return None
