"""Fixtures of the contract tests: one Template per session on the shared localnet, helpers
that walk a job to any stage, exact balance snapshots and hand-built (malicious) groups."""

from __future__ import annotations

import hashlib
import itertools
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h3
import pytest
from algosdk import transaction
from algosdk.account import generate_account
from algosdk.atomic_transaction_composer import AtomicTransactionComposer
from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.client_base import Signer, execute, suggested, twsig
from mob.contracts.clients.job_client import JobClient
from mob.contracts.clients.nft import cell_unit_name, mint_map_nft
from mob.contracts.clients.template_client import JobRequest, TemplateClient, TemplateParams
from mob.contracts.constants import TaskKind
from mob.localnet.testing import LocalnetHandle


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Slow contract tests (long property run, benchmark) run only with `-m slow` or
    MOB_RUN_SLOW=1; the default run keeps their small versions."""
    if "slow" in (config.getoption("-m") or "") or os.environ.get("MOB_RUN_SLOW"):
        return
    skip = pytest.mark.skip(reason="slow: run with -m slow or MOB_RUN_SLOW=1")
    here = os.path.dirname(__file__)
    for item in items:
        if "slow" in item.keywords and str(item.fspath).startswith(here):
            item.add_marker(skip)


PARAMS = TemplateParams(
    step_bps=100,
    step_floor=1_000,
    collateral_bps=2_000,
    min_duration=10,
    max_duration=30 * 86_400,
    commission_bps=500,
)
BID_WINDOW = 60
EXEC_WINDOW = 600
REVIEW = 60
_cells = itertools.count()


def fresh_cell() -> int:
    """A different res-12 Moon cell per call, so pioneer registry entries never collide."""
    i = next(_cells)
    return int(h3.str_to_int(h3.latlng_to_cell(-60.0 + 0.01 * i, 10.0 + 0.013 * i, 12)))


@dataclass
class Job:
    """A job walked to some stage by the `market` helpers."""

    job_id: int
    client: Signer
    cell: int
    providers: list[Signer] = field(default_factory=list)
    provider: Signer | None = None
    price: int = 0
    app: JobClient | None = None
    escrow: Signer | None = None
    nft: int = 0


@dataclass
class Market:
    ln: LocalnetHandle
    algod: AlgodClient
    tc: TemplateClient
    admin: Signer

    def accounts(self, n: int, amount: int = 100_000_000) -> list[Signer]:
        """`n` fresh funded accounts in one group (one block)."""
        out: list[Signer] = []
        atc = AtomicTransactionComposer()
        disp = Signer(self.ln.dispenser_address, self.ln.dispenser_key)
        for _ in range(n):
            sk, addr = generate_account()  # type: ignore[no-untyped-call]
            out.append(Signer(addr, sk))
            pay = transaction.PaymentTxn(disp.address, suggested(self.algod), addr, amount)
            atc.add_transaction(twsig(pay, disp))
        if amount > 0:
            execute(self.algod, atc)
        return out

    def empty_account(self) -> Signer:
        sk, addr = generate_account()  # type: ignore[no-untyped-call]
        return Signer(addr, sk)

    def now(self) -> int:
        return self.ln.latest_timestamp()

    def request(
        self,
        client: Signer,
        *,
        bid_window: int = BID_WINDOW,
        exec_window: int = EXEC_WINDOW,
        **over: Any,
    ) -> Job:
        """Post a job; windows are relative to the chain's time now (long windows let a job be
        shared by tests whose neighbours move time on)."""
        now = self.now()
        cell = over.pop("cell", None) or fresh_cell()
        fields: dict[str, Any] = {
            "kind": TaskKind.MAP,
            "cell": cell,
            "spec_hash": hashlib.sha256(f"spec {cell}".encode()).digest(),
            "spec_cid": "QmSpec" + "x" * 40,
            "reserve": 10_000_000,
            "bid_deadline": now + bid_window,
            "exec_deadline": now + bid_window + exec_window,
            "review_window": REVIEW,
        }
        fields.update(over)
        job_id, _ = self.tc.request_job(client, JobRequest(**fields))
        return Job(job_id=job_id, client=client, cell=cell)

    def open_job(self, prices: list[int], **over: Any) -> Job:
        """Request a job and place one bid per price, each from a fresh provider."""
        people = self.accounts(1 + len(prices))
        job = self.request(people[0], **over)
        for who, price in zip(people[1:], prices, strict=True):
            self.tc.bid(who, job.job_id, price)
        job.providers = people[1:]
        if prices:
            job.provider = people[len(prices)]
            job.price = prices[-1]
        return job

    def past_bid_deadline(self, bid_window: int = BID_WINDOW) -> None:
        self.ln.advance_time(bid_window + 5)

    def awarded_job(self, prices: list[int] | None = None, **over: Any) -> Job:
        job = self.open_job(prices or [5_000_000], **over)
        self.past_bid_deadline(over.get("bid_window", BID_WINDOW))
        app_id, _ = self.tc.award(job.client, job.job_id)
        job.app = JobClient(self.algod, app_id)
        return job

    def funded_job(self, **over: Any) -> Job:
        job = self.awarded_job(**over)
        job.escrow = self.empty_account()
        assert job.app is not None
        job.app.fund(job.client, job.escrow)
        return job

    def mint(self, creator: Signer, cell: int, **over: Any) -> int:
        fields: dict[str, Any] = {
            "cid": "QmMap" + str(cell)[:41],
            "unit_name": cell_unit_name(cell),
        }
        fields.update(over)
        return mint_map_nft(self.algod, creator, **fields)

    def delivered_job(self, **over: Any) -> Job:
        job = self.funded_job(**over)
        assert job.provider is not None and job.app is not None
        job.nft = self.mint(job.provider, job.cell)
        job.app.deliver(job.provider, job.nft)
        return job

    # -- observation ------------------------------------------------------------------------
    def balance(self, address: str) -> int:
        return int(self.algod.account_info(address)["amount"])  # type: ignore[index, call-overload]

    def balances(self, *addresses: str) -> dict[str, int]:
        return {a: self.balance(a) for a in addresses}

    def asset_amount(self, address: str, asset: int) -> int | None:
        try:
            info = self.algod.account_asset_info(address, asset)
        except Exception:
            return None
        return int(info["asset-holding"]["amount"])  # type: ignore[index, call-overload]


@pytest.fixture(scope="session")
def market(localnet: LocalnetHandle) -> Market:
    algod = localnet.algod()
    sk, addr = localnet.new_account(1_000_000_000)
    admin = Signer(addr, sk)
    tc = TemplateClient.deploy(algod, admin, PARAMS)
    return Market(ln=localnet, algod=algod, tc=tc, admin=admin)


@pytest.fixture
def deltas(market: Market) -> Callable[..., Callable[[], dict[str, int]]]:
    """`d = deltas(a, b); ...; d()` -> balance change of each address since the snapshot."""

    def snap(*addresses: str) -> Callable[[], dict[str, int]]:
        before = market.balances(*addresses)

        def diff() -> dict[str, int]:
            return {a: market.balance(a) - before[a] for a in addresses}

        return diff

    return snap


LIST_PRICE = 2_000_000  # price of the shared listing (listed_b)
LONG = 10 * 86_400  # windows no neighbour's time step can close during a session


@pytest.fixture(scope="module")
def shared_open_job(market: Market) -> Job:
    """An OPEN job with one 5 Algo bid and a 10-day bid window, for auction-rule failures
    (a refused bid changes nothing, so they can share it)."""
    return market.open_job([5_000_000], bid_window=LONG)


@pytest.fixture(scope="module")
def shared_funded_job(market: Market) -> Job:
    """A FUNDED job with a 10-day execution window, for refused deliveries."""
    return market.funded_job(exec_window=LONG)


# -- shared jobs of the per-method attack tests (module scope: a refused group changes nothing) -


@pytest.fixture(scope="module")
def mallory(market: Market) -> Signer:
    """The attacker: wrong receiver, foreign payer, rekey target (its key signs), close-to."""
    return market.accounts(1, 1_000_000_000)[0]


@pytest.fixture(scope="module")
def award_ready(market: Market) -> Job:
    """OPEN with one bid, past its bid deadline, 10-day execution window: refused awards."""
    job = market.open_job([5_000_000], exec_window=LONG)
    market.past_bid_deadline()
    return job


@pytest.fixture(scope="module")
def clean_funded(market: Market) -> Job:
    """FUNDED; its provider holds no asset, so it can close its account (protocol)."""
    return market.funded_job(exec_window=LONG)


@pytest.fixture(scope="module")
def delivered(market: Market) -> Job:
    """DELIVERED with a 10-day review window: refused settlements and collects."""
    return market.delivered_job(exec_window=LONG, review_window=LONG)


def _settled(market: Market) -> Job:
    job = market.delivered_job()
    assert job.app is not None
    job.app.confirm(job.client, 5)
    return job


@pytest.fixture(scope="module")
def settled_a(market: Market) -> Job:
    """Confirmed: its client holds the cell's registered map NFT (not its creator)."""
    return _settled(market)


@pytest.fixture(scope="module")
def settled_b(market: Market) -> Job:
    return _settled(market)


@pytest.fixture(scope="module")
def prepared_a(market: Market, settled_a: Job) -> Job:
    """settled_a's client holds the cell's registered map and may list it: refused listing
    groups [pay, prepare_listing, axfer, list_nft] share it (prepare_listing never runs alone,
    `list_in_group`, so a refused group leaves no listing box)."""
    assert market.tc.listing(settled_a.nft) is None
    return settled_a


@pytest.fixture(scope="module")
def listed_b(market: Market, settled_b: Job) -> Job:
    """settled_b's NFT actively listed at LIST_PRICE: refused buys."""
    market.tc.list_nft(settled_b.client, settled_b.nft, settled_b.cell, 0, LIST_PRICE)
    return settled_b


@pytest.fixture
def settled(market: Market) -> Job:
    """A confirmed job: the client holds the NFT, the provider is the cell's pioneer."""
    return _settled(market)


# -- solvency invariant (tests/contracts/solvency.py) -------------------------------------------
_WATCHERS: dict[str, Any] = {}


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "solvency_known(*rules): solvency findings a test provokes on purpose"
    )


@pytest.fixture(scope="session", autouse=True)
def _solvency_from_here(request: pytest.FixtureRequest) -> None:
    """Watch from the first contract test on: under pytest-xdist, tests of other packages
    (robot daemons, demos) may have run on this worker's localnet before, and their markets
    are not this invariant's to rebuild (it follows a market from its creation, or not at all).
    Set up before the session's `market`, so that its creation is seen; tests/conftest.py keeps
    every contract module on one worker, one after another."""
    here = Path(__file__).parent
    if os.environ.get("MOB_SOLVENCY") == "0" or not any(
        "localnet" in it.fixturenames and here in it.path.parents for it in request.session.items
    ):
        return  # no contract test on the chain in this run (the fast lane): start nothing
    from tests.contracts.solvency import SolvencyWatcher

    ln: LocalnetHandle = request.getfixturevalue("localnet")
    if ln.algod_server not in _WATCHERS:
        watcher = _WATCHERS[ln.algod_server] = SolvencyWatcher(ln.algod())
        status: Any = watcher.algod.status()
        watcher.last_round = int(status["last-round"])


@pytest.fixture(autouse=True)
def solvency_invariant(request: pytest.FixtureRequest) -> Any:
    """After every group a test sends (hook on `POST /v2/transactions`) and once more at its
    end (blocks made by fixtures or threads), the market's solvency invariant must hold. Only for
    tests on the chain; `@pytest.mark.solvency_known("rule", ...)` lists findings a test provokes
    on purpose (reported, not failed)."""
    if "localnet" not in request.fixturenames or os.environ.get("MOB_SOLVENCY") == "0":
        yield None
        return
    from tests.contracts.solvency import SolvencyWatcher, hooked, raise_on

    ln: LocalnetHandle = request.getfixturevalue("localnet")
    watcher = _WATCHERS.get(ln.algod_server)
    if watcher is None:
        watcher = _WATCHERS[ln.algod_server] = SolvencyWatcher(ln.algod())
    known = {r for m in request.node.iter_markers("solvency_known") for r in m.args}
    watcher.check()  # blocks of fixtures set up for this test
    with hooked(watcher):
        yield watcher
    watcher.check()
    # every finding not reported yet (also those of module / session fixtures set up before)
    start, watcher.reported = watcher.reported, len(watcher.findings)
    raise_on(watcher.findings[start:], known)


def pytest_terminal_summary(terminalreporter: Any) -> None:
    for w in _WATCHERS.values():
        terminalreporter.write_line(
            f"solvency invariant: {w.groups_checked} groups in {w.last_round} rounds checked "
            f"in {w.seconds:.1f} s, {len(w.findings)} findings"
        )
        for f in w.findings[:20]:
            terminalreporter.write_line(f"  {f}")
