"""Sub-jobs between daemons (Algorithm 1 hybrid mode; issue 17 item 3), on the localnet over a
real Zenoh router, with two robots where only a hybrid bid can win.

The client orders the processing of a cell's hyperspectral image and lets the image be bought
(`parts=("image",)`). `j100_0004` processes but carries no camera; `imager` (a datasheet file of
the user's own: a camera, no processing unit) cannot process. Neither can do the whole task:
the processor asks the mesh for a quote of the image, the imager checks the job on chain and
answers with a signed quote, the processor's hybrid bid (its processing + the quote) wins, and
on FUNDED it requests the image on chain as a job only the imager may bid on. The imager bids
its quoted price, delivers its image NFT and is paid through that job's own Job app; the
processor then processes, cites the image NFT in its product and delivers to the client. The
processor is killed (-9) once its sub-job is on chain and resumes that order on restart.
"""

from __future__ import annotations

import base64
import json
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import h3
import pytest

from mob.contracts.clients.template_client import JobInfo
from mob.contracts.constants import TaskKind as ChainKind
from mob.engine.datasheet import get_datasheet
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.audit.indexer import AuditIndex
from mob.robot_client.audit.reports import job_timeline
from mob.robot_client.customer import Buyer, OrderRequest, Policy, read_order
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.maps.verify import verify_asset
from mob.robot_client.mesh.transport import MeshConfig, MeshTransport, SubJobQuote, check_signed
from tests.robot_client.robot.daemon_helpers import (
    cell_near,
    make_robot,
    new_market,
    wait_until,
    zenoh_router,
)

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")

CELL = cell_near(8.0, 6.0)


def _imager_sheet(path: Path) -> Path:
    """The user's own robot: j100_0006's camera and platform, no processing unit."""
    base = get_datasheet("j100_0006").model_dump(mode="json")
    base.update(
        name="imager",
        source="test",
        processing_power_w=0.0,
        processing_time_s=0.0,
        reconstructed={},
    )
    path.write_text(json.dumps([base]))
    return path


def test_only_the_hybrid_bid_wins_and_the_part_is_its_own_job(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    assert ipfs_node.api
    tc, client = new_market(localnet)
    sheets = _imager_sheet(tmp_path / "robots.json")
    with zenoh_router() as router:
        proc = make_robot(
            localnet, tmp_path, "proc", "j100_0004", tc.app_id, str(ipfs_node.api), (4.0, 3.0),
            mesh_connect=[router],
        )  # fmt: skip
        imager = make_robot(
            localnet, tmp_path, "imager", "imager", tc.app_id, str(ipfs_node.api), (10.0, 2.0),
            mesh_connect=[router], datasheet_file=sheets,
        )  # fmt: skip
        robots = [proc, imager]
        for r in robots:
            r.start()
        mesh = MeshTransport(MeshConfig(connect=[router]), client.private_key)
        ipfs = IpfsClient(ipfs_node.api)
        try:
            for r in robots:
                r.wait_ready()
            buyer = Buyer(
                localnet.algod(), tc.app_id, client, ipfs=ipfs, mesh=mesh,
                orders_dir=tmp_path / "orders",
            )  # fmt: skip
            order = OrderRequest(
                kind="process",
                cell=CELL,
                parts=("image",),
                reserve_microalgo=400_000_000,
                bid_window_s=12,
                exec_window_s=240,
                review_window_s=10,
            )
            with ThreadPoolExecutor(1) as pool:
                running = pool.submit(buyer.run, order, policy=Policy.VERIFY)

                # a kill -9 of the processor once its sub-job is on chain: the restart
                # resumes that order from its journal, it does not request the part again
                def sub_job_id() -> int:
                    recs = proc.status().jobs
                    return next((p.sub_job_id for r in recs.values() for p in r.parts), 0)

                wait_until(lambda: sub_job_id() > 0, 90, "the sub-job requested")
                proc.kill9()
                proc.start()
                res = running.result(timeout=300)
            assert res.outcome == "settled", res
            assert res.winner == proc.address and res.verify_ok

            # the imager could not bid on the parent; the processor's bid was hybrid
            assert imager.status().jobs[res.job_id].decision_text == "declined:cannot_process"
            wait_until(lambda: proc.status().jobs[res.job_id].outcome == "settled", 30, "seen")
            rec = proc.status().jobs[res.job_id]
            assert rec.mode == "hybrid"
            (part,) = rec.parts
            assert (part.kind, part.provider, part.outcome) == ("image", imager.address, "settled")
            assert part.sub_job_id != res.job_id and part.asset_id

            # the part was its own job on chain: requested by the processor, only the imager
            # admitted, at the quoted price, and settled through its own Job app
            sub = read_order(proc.cfg.state_dir / "orders" / part.order)
            assert sub is not None and sub.result is not None and sub.result.outcome == "settled"
            assert sub.result.winner == imager.address
            assert sub.result.price_microalgo == part.price_microalgo
            assert sub.result.resumes >= 1 and proc.kills == 1
            assert tc.job_counter() == 2  # the parent and one sub-job, also after the kill
            if tc.job_exists(part.sub_job_id):  # a closed job's box is gone
                info: JobInfo = tc.job(part.sub_job_id)
                assert info.invited == imager.address and info.client == proc.address
                assert ChainKind(info.kind) == ChainKind.IMAGE
            assert sub.record.order.invited == imager.address
            assert sub.record.order.parent_job == res.job_id
            assert h3.str_to_int(sub.record.order.cell) == h3.str_to_int(CELL)

            # the quote in the sub-job's spec is the imager's signature over that price
            env, body = check_signed(base64.b64decode(sub.record.order.quote), "quote")
            assert isinstance(body, SubJobQuote) and env.sender == imager.address
            assert (body.to, body.job_id, body.kind) == (proc.address, res.job_id, "image")
            assert body.price_microalgo == part.price_microalgo

            # money: the imager earned the quote, the processor the parent's price
            wait_until(
                lambda: imager.status().jobs[part.sub_job_id].outcome == "settled", 30, "paid"
            )
            rep_i, rep_p = tc.reputation(imager.address), tc.reputation(proc.address)
            assert rep_i is not None and (rep_i.completed, rep_i.earned) == (
                1,
                part.price_microalgo,
            )
            assert rep_p is not None and (rep_p.completed, rep_p.earned) == (
                1,
                res.price_microalgo,
            )
            assert res.price_microalgo > part.price_microalgo  # its processing on top

            # the audit finds the sub-contract in chain data alone
            idx = AuditIndex(tmp_path / "audit.sqlite")
            idx.sync(localnet.algod())
            parent = job_timeline(idx, tc.app_id, res.job_id)
            (link,) = parent.sub_jobs
            assert (link["job_id"], link["invited"], link["winner"]) == (
                part.sub_job_id,
                imager.address,
                imager.address,
            )
            assert (link["client"], link["price"], link["status"]) == (
                proc.address,
                part.price_microalgo,
                "settled",
            )
            child = job_timeline(idx, tc.app_id, part.sub_job_id)
            assert (child.invited, child.parent, child.sub_jobs) == (imager.address, res.job_id, [])
            assert parent.invited is None and parent.parent is None
            idx.close()

            # the product cites the image NFT it was made from; the image is the processor's
            keep: dict[str, bytes] = {}
            report = verify_asset(res.asset_id, algod=localnet.algod(), ipfs=ipfs, keep=keep)
            assert report.ok, report
            sidecar = json.loads(keep["sidecar"])
            assert sidecar["kind"] == "process"
            assert sidecar["inputs"] == [{"asset_id": part.asset_id}]
            held = localnet.algod().account_asset_info(proc.address, part.asset_id)
            assert held["asset-holding"]["amount"] == 1  # type: ignore[call-overload]
        finally:
            for r in robots:
                r.stop()
            mesh.close()
            ipfs.close()
