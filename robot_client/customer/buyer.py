"""A client of one Template placing orders: the façade callers (`mob order`, `mob demo`, the
tests) hold.

It only carries the client's sessions - algod, the Template client, the key, the IPFS node,
the Zenoh session and the bid notices heard on it - and opens each order's journal around an
`OrderRun`, which is Algorithm 2 itself. Every order has its own state directory: given, or
`<orders_dir>/<name>`.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from pathlib import Path
from typing import Any

from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.box_carrier import ensure_carrier
from mob.contracts.clients.client_base import Signer
from mob.contracts.clients.template_client import REQUEST_ID_WINDOW, TemplateClient
from mob.robot_client.customer.auction import BidNotices
from mob.robot_client.customer.coalesce import CoalescedRuns
from mob.robot_client.customer.order import OrderRequest
from mob.robot_client.customer.reauction import RetryPolicy
from mob.robot_client.customer.record import (
    OrderResult,
    Progress,
    check_order_name,
    default_order_name,
    open_order_journal,
)
from mob.robot_client.customer.review import Policy
from mob.robot_client.customer.run import Decide, OrderRun
from mob.robot_client.errors import OrderError

#: the widest request window a client may ask for (6 + 7 x 4 carrier calls; a group holds 16)
MAX_REQUEST_WINDOW = 34


class Buyer:
    """A client of one Template: runs its orders as journalled `OrderRun`s (thread-safe per
    order: each has its own journal)."""

    def __init__(
        self,
        algod: AlgodClient,
        app_id: int,
        client: Signer,
        *,
        ipfs: Any = None,
        mesh: Any = None,
        orders_dir: Path | str | None = None,
        request_window: int = REQUEST_ID_WINDOW,
        max_requests_in_flight: int | None = None,
    ) -> None:
        if not REQUEST_ID_WINDOW <= request_window <= MAX_REQUEST_WINDOW:
            raise OrderError(
                f"request_window: {request_window} is not in "
                f"{REQUEST_ID_WINDOW}..{MAX_REQUEST_WINDOW}"
            )
        if max_requests_in_flight is not None and max_requests_in_flight < 1:
            raise OrderError(f"max_requests_in_flight: {max_requests_in_flight} is below 1")
        self.algod = algod
        self.tc = TemplateClient(algod, app_id)
        self.client = client
        self.ipfs = ipfs
        self.mesh = mesh
        self.orders_dir = None if orders_dir is None else Path(orders_dir).expanduser()
        self.notices = None if mesh is None else BidNotices(mesh, app_id)
        # job ids a request references: beyond the call's own 6, on calls to this client's
        # box-reference carrier app (`box_carrier`), created on the first request that needs it
        self.request_window = request_window
        self._carrier: int | None = None
        self._carrier_lock = threading.Lock()
        # the withdrawals of this account's orders, one at a time (`coalesce`; 12 refused
        # `refund_positive` groups a run at 10 orders per client before)
        self.withdrawals = CoalescedRuns()
        # requests of this client's orders sent and not yet decided, at most this many: a
        # request lands only while fewer than `request_window` others land before it, and
        # each refused one costs the node a whole evaluator run (None: no limit)
        self.requests_in_flight: AbstractContextManager[Any] = (
            threading.BoundedSemaphore(max_requests_in_flight)
            if max_requests_in_flight is not None
            else nullcontext()
        )

    def carrier(self) -> int:
        """This client's box-reference carrier app (found, or created once)."""
        with self._carrier_lock:
            if self._carrier is None:
                self._carrier = ensure_carrier(self.algod, self.client)
            return self._carrier

    @contextmanager
    def place(
        self,
        order: OrderRequest,
        *,
        policy: Policy | None = Policy.VERIFY,
        decide: Decide | None = None,
        progress: Progress | None = None,
        tidy: bool = True,
        state_dir: Path | str | None = None,
        name: str | None = None,
        retry: RetryPolicy | None = None,
    ) -> Iterator[OrderRun]:
        """A new order journalled in `state_dir` (default `<orders_dir>/<name>`), held open
        while the caller drives it (`OrderRun.drive`, or its steps one by one); `retry`: how a
        failed job is re-auctioned (default: not)."""
        name = check_order_name(name or default_order_name(order))
        self.preflight(order)  # before the journal: a refused order leaves nothing behind
        if state_dir is None:
            if self.orders_dir is None:
                raise OrderError("state_dir: an order needs a state directory (or orders_dir)")
            state_dir = self.orders_dir / name
        with open_order_journal(state_dir) as journal:
            yield OrderRun.place(
                self,
                journal,
                state_dir,
                order,
                name=name,
                policy=policy,
                decide=decide,
                progress=progress,
                tidy=tidy,
                retry=retry,
            )

    def preflight(self, order: OrderRequest) -> None:
        """Check what the chain and the IPFS node would refuse, before anything is created:
        the Template exists, the windows are within its durations, the IPFS node answers.
        Raises `OrderError` naming the field (an unreachable node: its own outage error)."""
        from algosdk.error import AlgodHTTPError

        from mob.contracts.errors import NotFoundError
        from mob.robot_client.health.failure_policy import classify

        try:
            prm = self.tc.params()
        except (AlgodHTTPError, NotFoundError, KeyError) as exc:
            if classify(exc) is not None:
                raise  # algod failing, not saying there is no such app
            raise OrderError(
                f"app_id: no Template app {self.tc.app_id} on this algod ({exc})"
            ) from None
        lo, hi = prm.min_duration, prm.max_duration
        for field, value in (
            ("bid_window_s", order.bid_window_s),
            ("review_window_s", order.review_window_s),
        ):
            if not lo <= value <= hi:
                raise OrderError(
                    f"{field}: {value} s is outside the Template's durations [{lo}, {hi}] s"
                )
        if order.exec_window_s > hi:
            raise OrderError(
                f"exec_window_s: {order.exec_window_s} s is longer than the Template's longest"
                f" window {hi} s"
            )
        if self.ipfs is not None:
            self.ipfs.id()  # the spec is pinned first: an unreachable node fails here

    @contextmanager
    def reopen(
        self,
        state_dir: Path | str,
        *,
        policy: Policy | None = None,
        decide: Decide | None = None,
        progress: Progress | None = None,
    ) -> Iterator[OrderRun]:
        """The order journalled in `state_dir` (`OrderRun.reopen`), held open meanwhile."""
        with open_order_journal(state_dir, must_exist=True) as journal:
            yield OrderRun.reopen(
                self, journal, state_dir, policy=policy, decide=decide, progress=progress
            )

    def run(self, order: OrderRequest, **kw: Any) -> OrderResult:
        """Place `order` and drive it to the end (keywords of `place`); a killed run is
        continued with `resume(state_dir)`."""
        with self.place(order, **kw) as run:
            return run.drive()

    def resume(self, state_dir: Path | str, **kw: Any) -> OrderResult:
        """Continue the order journalled in `state_dir` (after a crash or kill -9): settle its
        pending groups, then carry on from the chain's state (keywords of `reopen`)."""
        with self.reopen(state_dir, **kw) as run:
            return run.drive()
