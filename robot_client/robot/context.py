"""What every phase of the robot daemon shares: who the robot is and the handles it acts with.

The daemon's phases (`auction`, `delivery`, `bookkeeping`) are separate objects so each stays
small; they all need the same configuration, datasheet, signer, chain, journal and failpoints,
the IPFS and mesh connections opened once, and which services are down (`outages`). `RobotContext` holds exactly those, built once
by `RobotDaemon`, and nothing that changes per job.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from typing import Any

from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.template_client import TemplateClient
from mob.core.keys import Signer
from mob.engine.datasheet import Datasheet
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.chain.market import Market
from mob.robot_client.health.failure_policy import Outages
from mob.robot_client.robot.config import DaemonConfig
from mob.robot_client.robot.executor import Frame
from mob.robot_client.robot.facts import Facts
from mob.robot_client.robot.failpoints import Failpoints

log = logging.getLogger(__name__)


@dataclass
class RobotContext:
    cfg: DaemonConfig
    ds: Datasheet
    me: Signer
    algod: AlgodClient
    journal: TxnJournal
    market: Market
    frame: Frame
    facts: Facts = field(init=False)
    faults: Failpoints = field(init=False)
    stop_event: threading.Event = field(default_factory=threading.Event)
    outages: Outages = field(default_factory=Outages)  # the services down right now
    mesh: Any = None  # the Zenoh transport, when the robot is on the mesh
    _ipfs: Any = None

    def __post_init__(self) -> None:
        self.facts = Facts(self.journal)
        self.faults = Failpoints(self.cfg.fault, self.facts)
        self.outages.who = f"robot {self.ds.name}"

    @property
    def tc(self) -> TemplateClient:
        return self.market.tc

    def ipfs(self) -> Any:
        """The IPFS client, opened on first use; None when no node is reachable."""
        if self._ipfs is None:
            from mob.robot_client.ipfs.client import IpfsClient, resolve_api

            try:
                self._ipfs = IpfsClient(resolve_api(self.cfg.ipfs_api))
            except Exception as exc:  # no node configured
                log.warning("no IPFS node: %s", exc)
                return None
        return self._ipfs
