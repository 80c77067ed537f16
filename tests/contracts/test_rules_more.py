"""One `test_fail_<rule>` per named rule that had none: each sends a group the honest client
never sends (wrong receiver, rekey or close set, another asset, a second delivery, a stranger's
reject, a re-listing...) to the real contracts and asserts that exactly that rule refuses it.

Rules guarding the same check in several methods (`pay_*` in request_job / award /
prepare_listing / buy, `nft_*` in Job.deliver and Template.list_nft, ...) are parametrized by
method. A refused group changes nothing, so the attacks share module-scoped jobs with long
windows. Rules no outside group can reach are listed with their reason in
`test_rule_coverage.EXEMPT`; `test_router_checks_txn_argument_type` shows that the attack
behind the `*_type` rules is refused anyway (by the ABI router, before the method body).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import pytest
from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer, TransactionWithSigner
from algosdk.error import AlgodHTTPError

from mob.contracts.clients.client_base import Signer, execute, map_error, program, suggested, twsig
from mob.contracts.clients.job_client import INNER, JobClient
from mob.contracts.clients.nft import cell_unit_name, metadata_hash
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR
from mob.contracts.constants import (
    MAX_PRICE,
    MAX_REASON_LEN,
    Status,
    job_box_name,
    listing_box_name,
    pioneer_box_name,
    rep_box_name,
)
from mob.contracts.errors import RuleViolation, TransactionRejected
from mob.contracts.tools.build import assemble
from tests.contracts.conftest import LONG, PARAMS, Job, Market, fresh_cell
from tests.contracts.helpers import MIN_FEE, fails

LIST_PRICE = 2_000_000


# -- fixtures -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mallory(market: Market) -> Signer:
    """The attacker: wrong receiver, foreign payer, rekey target (its key signs), close-to."""
    return market.accounts(1, 1_000_000_000)[0]


@pytest.fixture(scope="module")
def awarded(market: Market) -> Job:
    """AWARDED, 10-day execution window: refused fund groups."""
    return market.awarded_job(exec_window=LONG)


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


@pytest.fixture(scope="module")
def bought_job(market: Market, settled_a: Job) -> Job:
    """FUNDED job on settled_a's cell whose provider is settled_a's client: it holds the
    cell's registered map without having minted it (a bought map), so it may close its
    holding of it - the creator cannot (protocol)."""
    (client,) = market.accounts(1)
    provider = settled_a.client
    job = market.request(client, cell=settled_a.cell, exec_window=LONG)
    market.tc.bid(provider, job.job_id, 5_000_000)
    market.past_bid_deadline()
    app_id, _ = market.tc.award(client, job.job_id)
    job.app = JobClient(market.algod, app_id)
    job.provider, job.price, job.nft = provider, 5_000_000, settled_a.nft
    job.escrow = market.empty_account()
    job.app.fund(client, job.escrow)
    return job


# -- group builders -----------------------------------------------------------------------------


def _pay(
    market: Market, sender: Signer, receiver: str, amount: int, **kw: Any
) -> TransactionWithSigner:
    sp = suggested(market.algod)
    if "fee" in kw:
        sp.fee = kw.pop("fee")
    return twsig(transaction.PaymentTxn(sender.address, sp, receiver, amount, **kw), sender)


def _axfer(
    market: Market, sender: Signer, receiver: str, amount: int, asset: int, **kw: Any
) -> TransactionWithSigner:
    sp = suggested(market.algod)
    txn = transaction.AssetTransferTxn(sender.address, sp, receiver, amount, asset, **kw)
    return twsig(txn, sender)


def _lmbr() -> int:
    from mob.contracts.constants import LISTING_BOX, box_mbr

    return ASSET_OPTIN_MBR + box_mbr(listing_box_name(1), LISTING_BOX.fixed_size)


def _add_prepare_listing(
    market: Market,
    atc: AtomicTransactionComposer,
    seller: Signer,
    job: Job,
    pay: TransactionWithSigner,
    fee: int | None = None,
) -> None:
    tc = market.tc
    sp = suggested(market.algod, 1)
    if fee is not None:
        sp.fee = fee  # type: ignore[assignment]
    atc.add_method_call(
        app_id=tc.app_id,
        method=tc.prog.method("prepare_listing"),
        sender=seller.address,
        sp=sp,
        signer=seller.signer,
        method_args=[pay, job.nft, job.cell, 0],
        boxes=[
            (tc.app_id, listing_box_name(job.nft)),
            (tc.app_id, pioneer_box_name(job.cell, 0)),
            (tc.app_id, rep_box_name(seller.address)),
        ],
    )


def _add_list_nft(
    market: Market,
    atc: AtomicTransactionComposer,
    seller: Signer,
    xfer: TransactionWithSigner,
    price: int = LIST_PRICE,
    fee: int | None = None,
) -> None:
    tc = market.tc
    sp = suggested(market.algod)
    if fee is not None:
        sp.fee = fee  # type: ignore[assignment]
    asset = int(xfer.txn.index)  # type: ignore[attr-defined]
    atc.add_method_call(
        app_id=tc.app_id,
        method=tc.prog.method("list_nft"),
        sender=seller.address,
        sp=sp,
        signer=seller.signer,
        method_args=[xfer, price],
        boxes=[(tc.app_id, listing_box_name(asset))],
    )


def _list(
    market: Market,
    seller: Signer,
    xfer: TransactionWithSigner,
    *,
    before: tuple[TransactionWithSigner, ...] = (),
    price: int = LIST_PRICE,
    prepare: Job | None = None,
) -> None:
    """[before..., (pay, prepare_listing by `prepare.client`,) axfer (the ABI argument),
    appl list_nft(axfer, price)]; without `prepare` on an existing listing box."""
    atc = AtomicTransactionComposer()
    for t in before:
        atc.add_transaction(t)
    if prepare is not None:
        holder = prepare.client
        pay = _pay(market, holder, market.tc.address, _lmbr())
        _add_prepare_listing(market, atc, holder, prepare, pay)
    _add_list_nft(market, atc, seller, xfer, price)
    execute(market.algod, atc)


def _delivery(
    market: Market,
    job: Job,
    *,
    pay: TransactionWithSigner | None = None,
    xfer: TransactionWithSigner | None = None,
    mid: tuple[TransactionWithSigner, ...] = (),
    caller: Signer | None = None,
    deliver_caller: Signer | None = None,
    nft: int | None = None,
    bought: bool = False,
    deliver: bool = True,
    zero_fees: bool = False,
) -> None:
    """The honest delivery group [pay opt-in MBR, appl prepare_delivery, axfer NFT, appl
    deliver] with any part replaced; `mid` goes before it all (deliver must be two places
    after prepare_delivery, `deliver_in_group`), `caller` signs the app calls (a rekeyed
    provider), `deliver_caller` the last one."""
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    caller = caller or provider
    nft = nft or job.nft
    assert nft, "no NFT to deliver"
    st = jc.state()
    atc = AtomicTransactionComposer()
    if deliver:
        for t in mid:
            atc.add_transaction(t)
    pay = pay or _pay(market, provider, jc.address, ASSET_OPTIN_MBR)
    jc.add_call(
        atc,
        caller,
        "prepare_delivery",
        [pay, nft],
        inner=INNER["prepare"] + (1 if bought else 0),
        st=st,
        template_boxes=[pioneer_box_name(st.cell, st.kind)] if bought else None,
        fee=0 if zero_fees else None,
    )
    if deliver:
        xfer = xfer or _axfer(market, caller, jc.address, 1, nft)
        jc.add_call(atc, deliver_caller or caller, "deliver", [xfer], st=st, assets=[nft])
    execute(market.algod, atc)


def _assert_funded_untouched(job: Job) -> None:
    assert job.app is not None
    st = job.app.state()
    assert st.status == Status.FUNDED and st.nft == 0 and st.held_mbr == 0


def _mint(market: Market, creator: Signer, cell: int, **over: Any) -> int:
    """A map NFT of the right shape for `cell`, with AssetConfigTxn overrides (e.g. freeze,
    which `mob.contracts.clients.nft.mint_map_nft` does not expose)."""
    unit = cell_unit_name(cell)
    cid = "QmMap" + str(cell)[:41]
    fields: dict[str, Any] = {
        "total": 1,
        "decimals": 0,
        "default_frozen": False,
        "unit_name": unit,
        "asset_name": f"mob map {unit}",
        "manager": creator.address,
        "reserve": None,
        "freeze": None,
        "clawback": None,
        "url": f"ipfs://{cid}#arc3",
        "metadata_hash": metadata_hash({"name": f"map {unit}", "image": f"ipfs://{cid}"}),
        "strict_empty_address_check": False,
    }
    fields.update(over)
    txn = transaction.AssetConfigTxn(sender=creator.address, sp=suggested(market.algod), **fields)
    res = execute(market.algod, _atc(twsig(txn, creator)))
    return int(market.algod.pending_transaction_info(res.txids[0])["asset-index"])  # type: ignore[index, call-overload]


def _atc(*txns: TransactionWithSigner) -> AtomicTransactionComposer:
    atc = AtomicTransactionComposer()
    for t in txns:
        atc.add_transaction(t)
    return atc


def _as(owner: Signer, key_holder: Signer) -> Signer:
    """`owner`'s address signed with `key_holder`'s key (valid once owner is rekeyed to it)."""
    return Signer(owner.address, key_holder.private_key)


# -- Template: request_job ----------------------------------------------------------------------


def _request_args(market: Market, pay: TransactionWithSigner, **over: Any) -> list[Any]:
    now = market.now()
    cell = fresh_cell()
    fields: dict[str, Any] = {
        "kind": 0,
        "cell": cell,
        "spec_hash": hashlib.sha256(b"spec").digest(),
        "spec_cid": "QmSpec" + "x" * 40,
        "unit_name": cell_unit_name(cell).encode().ljust(8, b"\x00"),
        "reserve": 10_000_000,
        "min_price": 500_000,
        "bid_deadline": now + 60,
        "exec_deadline": now + 660,
        "review_window": 60,
    }
    fields.update(over)
    return [pay, *fields.values()]


def _request(
    market: Market, caller: Signer, pay: TransactionWithSigner, fee: int | None = None, **over: Any
) -> None:
    """request_job bypassing the client's validation: the contract must refuse on its own."""
    tc = market.tc
    args = _request_args(market, pay, **over)
    counter = tc.job_counter()
    boxes = [job_box_name(counter + 1), rep_box_name(caller.address), pioneer_box_name(args[2], 0)]
    try:
        tc.call(caller, "request_job", args, boxes=boxes, fee=fee)
    finally:
        assert tc.job_counter() == counter  # refused: no job id taken


@pytest.fixture
def requester(market: Market) -> Signer:
    return market.accounts(1)[0]


def test_fail_kind_valid(market: Market, requester: Signer) -> None:
    """Only the four task kinds exist (TaskKind 0..3)."""
    pay = market.tc.payment(requester, 1_000_000)
    with fails("kind_valid"):
        _request(market, requester, pay, kind=4)


def test_fail_cid_length(market: Market, requester: Signer) -> None:
    """The spec CID is required and bounded (the job box has a variable tail)."""
    tc = market.tc
    with fails("cid_length"):
        _request(market, requester, tc.payment(requester, 1_000_000), spec_cid="")
    with fails("cid_length"):
        _request(market, requester, tc.payment(requester, 1_000_000), spec_cid="Q" * 65)


def test_fail_spec_hash_set(market: Market, requester: Signer) -> None:
    """A zero spec hash commits the client to no spec: any map could be rejected."""
    with fails("spec_hash_set"):
        _request(market, requester, market.tc.payment(requester, 1_000_000), spec_hash=bytes(32))


def test_fail_unit_name_set(market: Market, requester: Signer) -> None:
    """A job recording an empty unit name could never be delivered (the delivery check needs a
    non-empty NFT unit name equal to it): the winner would forfeit its collateral to the
    client at liquidation."""
    with fails("unit_name_set"):
        _request(market, requester, market.tc.payment(requester, 1_000_000), unit_name=bytes(8))


# -- Template: incoming payments (pay_*) in request_job, award, prepare_listing, buy ----------


PAY_METHODS = ["request_job", "award", "prepare_listing", "buy"]


@dataclass
class PayAttack:
    """A bad payment: `caller` signs the app call(s) after it; `zero_fees` when the payment
    pays the whole group's fee (its sender closes)."""

    pay: TransactionWithSigner
    caller: Signer
    zero_fees: bool = False


def _bad_pay(
    market: Market, variant: str, who: Signer, app: str, amount: int, group_fee: int, m: Signer
) -> PayAttack:
    if variant == "receiver":  # paid to someone else: counted, never received
        return PayAttack(_pay(market, who, m.address, amount), who)
    if variant == "sender":  # someone else's payment counted as the caller's
        return PayAttack(_pay(market, m, app, amount), who)
    if variant == "rekey":  # the payment also hands the caller's account to mallory
        return PayAttack(_pay(market, who, app, amount, rekey_to=m.address), _as(who, m))
    assert variant == "close"  # the payment also sends the caller's remainder to mallory
    pay = _pay(market, who, app, amount, close_remainder_to=m.address, fee=group_fee)
    return PayAttack(pay, who, zero_fees=True)


def _pay_attack(market: Market, request: pytest.FixtureRequest, method: str, variant: str) -> None:
    """Send `method`'s honest group with the payment replaced by the `variant` attack, and
    check that nothing changed."""
    tc, m = market.tc, request.getfixturevalue("mallory")
    if method == "request_job":
        (who,) = market.accounts(1)
        a = _bad_pay(market, variant, who, tc.address, 1_000_000, 2 * MIN_FEE, m)
        _request(market, a.caller, a.pay, fee=0 if a.zero_fees else None)
    elif method == "award":
        job: Job = request.getfixturevalue("award_ready")
        who = job.client
        a = _bad_pay(market, variant, who, tc.address, tc.award_mbr(), 4 * MIN_FEE, m)
        try:
            tc.call(
                a.caller,
                "award",
                [a.pay, job.job_id],
                inner=2,
                boxes=[job_box_name(job.job_id), rep_box_name(who.address)],
                fee=0 if a.zero_fees else None,
            )
        finally:
            assert tc.job(job.job_id).status == Status.OPEN
    elif method == "prepare_listing":
        job = request.getfixturevalue("settled_b")
        # an account holding an asset cannot close (protocol): the closing payment comes
        # from one without the NFT, and the payment rule refuses it before the owner rule
        who = market.accounts(1)[0] if variant == "close" else job.client
        a = _bad_pay(market, variant, who, tc.address, _lmbr(), 5 * MIN_FEE, m)
        atc = AtomicTransactionComposer()
        _add_prepare_listing(market, atc, a.caller, job, a.pay, fee=0 if a.zero_fees else None)
        xfer = _axfer(market, a.caller, tc.address, 1, job.nft)
        _add_list_nft(market, atc, a.caller, xfer, fee=0 if a.zero_fees else None)
        before = tc.listing(job.nft)
        try:
            execute(market.algod, atc)
        finally:
            assert tc.listing(job.nft) == before
    else:
        assert method == "buy"
        job = request.getfixturevalue("listed_b")
        (who,) = market.accounts(1)
        a = _bad_pay(market, variant, who, tc.address, LIST_PRICE, 4 * MIN_FEE, m)
        atc = AtomicTransactionComposer()
        if not a.zero_fees:  # an opted-in account cannot close: the attack skips the opt-in
            atc.add_transaction(_axfer(market, who, who.address, 0, job.nft))
        sp = suggested(market.algod, 0 if a.zero_fees else 2)
        if a.zero_fees:
            sp.fee = 0  # type: ignore[assignment]
        atc.add_method_call(
            app_id=tc.app_id,
            method=tc.prog.method("buy"),
            sender=who.address,
            sp=sp,
            signer=a.caller.signer,
            method_args=[a.pay, job.nft, job.client.address],
            boxes=[
                (tc.app_id, listing_box_name(job.nft)),
                (tc.app_id, pioneer_box_name(job.cell, 0)),
                (tc.app_id, rep_box_name(job.provider.address)),  # type: ignore[union-attr]
            ],
        )
        try:
            execute(market.algod, atc)
        finally:
            listing = tc.listing(job.nft)
            assert listing is not None and listing.active and listing.seller == job.client.address
            assert market.asset_amount(tc.address, job.nft) == 1


@pytest.mark.parametrize("method", PAY_METHODS)
def test_fail_pay_receiver(market: Market, request: pytest.FixtureRequest, method: str) -> None:
    with fails("pay_receiver"):
        _pay_attack(market, request, method, "receiver")


@pytest.mark.parametrize("method", PAY_METHODS)
def test_fail_pay_sender(market: Market, request: pytest.FixtureRequest, method: str) -> None:
    with fails("pay_sender"):
        _pay_attack(market, request, method, "sender")


@pytest.mark.parametrize("method", PAY_METHODS)
def test_fail_pay_rekey_to_zero(
    market: Market, request: pytest.FixtureRequest, method: str
) -> None:
    with fails("pay_rekey_to_zero"):
        _pay_attack(market, request, method, "rekey")


@pytest.mark.parametrize("method", PAY_METHODS)
def test_fail_pay_close_to_zero(
    market: Market, request: pytest.FixtureRequest, method: str
) -> None:
    with fails("pay_close_to_zero"):
        _pay_attack(market, request, method, "close")


# -- Template: parameters, withdraw, close_job ------------------------------------------------


def _create_template(market: Market, args: list[int]) -> None:
    prog = program("MobTemplate")
    uints, byts = prog.global_schema
    atc = AtomicTransactionComposer()
    atc.add_method_call(
        app_id=0,
        method=prog.method("create"),
        sender=market.admin.address,
        sp=suggested(market.algod),
        signer=market.admin.signer,
        method_args=args,  # type: ignore[arg-type]
        approval_program=prog.approval,
        clear_program=prog.clear,
        global_schema=transaction.StateSchema(uints, byts),  # type: ignore[no-untyped-call]
        local_schema=transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        extra_pages=prog.extra_pages,
    )
    execute(market.algod, atc)


def _bad_params(market: Market, method: str, **over: int) -> None:
    args = PARAMS.model_copy(update=over).args()  # model_copy does not validate: raw values
    if method == "create":
        _create_template(market, args)
    else:
        try:
            market.tc.call(market.admin, "set_params", args)  # type: ignore[arg-type]
        finally:
            assert market.tc.params() == PARAMS


@pytest.mark.parametrize("method", ["create", "set_params"])
def test_fail_param_durations(market: Market, method: str) -> None:
    """A zero minimum window (a bid/review window of 0 s) or min above max is refused."""
    with fails("param_durations"):
        _bad_params(market, method, min_duration=0)
    with fails("param_durations"):
        _bad_params(market, method, min_duration=100, max_duration=99)


@pytest.mark.parametrize("method", ["create", "set_params"])
def test_fail_param_step_floor(market: Market, method: str) -> None:
    """A step floor above MAX_PRICE would freeze every auction (and bound the arithmetic)."""
    with fails("param_step_floor"):
        _bad_params(market, method, step_floor=MAX_PRICE + 1)


def test_fail_rep_exists(market: Market) -> None:
    """An account that never touched the market has nothing to withdraw."""
    (a,) = market.accounts(1)
    with fails("rep_exists"):
        market.tc.withdraw(a)


def test_fail_close_job_app(market: Market, settled_a: Job, clean_funded: Job) -> None:
    """Closing a final job id while naming a *live* Job app (holding collateral and the
    escrow's key) must not delete that app."""
    tc, live = market.tc, clean_funded.app
    assert live is not None
    g_sponsor = live.state().sponsor
    with fails("close_job_app"):
        tc.call(
            settled_a.client,
            "close_job",
            [settled_a.job_id, live.app_id, g_sponsor],
            inner=2,
            boxes=[job_box_name(settled_a.job_id), rep_box_name(g_sponsor)],
        )
    assert live.state().status == Status.FUNDED and tc.job_exists(settled_a.job_id)


def test_fail_close_sponsor(market: Market, settled_a: Job, mallory: Signer) -> None:
    """The freed app MBR is credited to the sponsor recorded in the Job, not to whoever the
    caller names."""
    tc, jc = market.tc, settled_a.app
    assert jc is not None
    with fails("close_sponsor"):
        tc.call(
            mallory,
            "close_job",
            [settled_a.job_id, jc.app_id, mallory.address],
            inner=2,
            boxes=[
                job_box_name(settled_a.job_id),
                rep_box_name(mallory.address),
                rep_box_name(settled_a.client.address),
            ],
        )
    assert tc.job_exists(settled_a.job_id) and jc.balance() > 0


# -- Template: resale --------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["list_nft", "delist"])
def test_fail_listing_prepared(market: Market, method: str) -> None:
    """Listing without prepare_listing (no registry check, no MBR: the NFT only moves to
    the seller itself), or delisting something never listed."""
    (owner,) = market.accounts(1)
    nft = market.mint(owner, fresh_cell())
    with fails("listing_prepared"):
        if method == "list_nft":
            _list(market, owner, _axfer(market, owner, owner.address, 1, nft))
        else:
            market.tc.delist(owner, nft)
    assert market.tc.listing(nft) is None


def test_fail_list_by_seller(market: Market, prepared_a: Job, mallory: Signer) -> None:
    """A stranger cannot activate someone else's prepared listing at a price of its choice
    (its transfer argument: its own opt-in to the NFT; list_nft is where list_in_group
    expects it)."""
    optin = _axfer(market, mallory, mallory.address, 0, prepared_a.nft)
    with fails("list_by_seller"):
        _list(market, mallory, optin, price=1, prepare=prepared_a)
    assert market.tc.listing(prepared_a.nft) is None


def test_fail_listing_inactive(market: Market, listed_b: Job) -> None:
    """An active listing cannot be listed again (e.g. to change its price under a buyer)."""
    seller = listed_b.client
    with fails("listing_inactive"):
        _list(market, seller, _axfer(market, seller, market.tc.address, 0, listed_b.nft), price=1)
    assert market.tc.listing(listed_b.nft).price == LIST_PRICE  # type: ignore[union-attr]


def test_fail_list_in_group(market: Market, prepared_a: Job) -> None:
    """prepare_listing alone (issue 12 finding 4: the inactive listing box it left behind
    blocked the NFT's next holder from listing, `listing_free`) or followed by anything but
    list_nft is refused; nothing is left behind."""
    seller, tc = prepared_a.client, market.tc
    atc = AtomicTransactionComposer()
    _add_prepare_listing(market, atc, seller, prepared_a, _pay(market, seller, tc.address, _lmbr()))
    with fails("list_in_group"):
        execute(market.algod, atc)
    atc = AtomicTransactionComposer()
    _add_prepare_listing(market, atc, seller, prepared_a, _pay(market, seller, tc.address, _lmbr()))
    atc.add_transaction(_axfer(market, seller, tc.address, 1, prepared_a.nft))
    atc.add_transaction(_pay(market, seller, seller.address, 0))  # not list_nft
    with fails("list_in_group"):
        execute(market.algod, atc)
    assert tc.listing(prepared_a.nft) is None
    assert market.asset_amount(seller.address, prepared_a.nft) == 1


def test_fail_price_range(market: Market, prepared_a: Job) -> None:
    """Below the protocol minimum balance a listing paid the pioneer 0 commission (issue 12
    finding 4); above MAX_PRICE the commission arithmetic could overflow."""
    seller = prepared_a.client
    for price in (0, 19, 99_999, MAX_PRICE + 1):
        xfer = _axfer(market, seller, market.tc.address, 1, prepared_a.nft)
        with fails("price_range"):
            _list(market, seller, xfer, price=price, prepare=prepared_a)
    assert market.asset_amount(seller.address, prepared_a.nft) == 1


# -- NFT transfer checks: Job.deliver and Template.list_nft ------------------------------------


NFT_METHODS = ["deliver", "list_nft"]


def _nft_attack(market: Market, request: pytest.FixtureRequest, method: str, variant: str) -> None:
    """The honest delivery / listing group with the NFT transfer replaced by `variant`."""
    m: Signer = request.getfixturevalue("mallory")
    if method == "deliver":
        job: Job = request.getfixturevalue(
            "bought_job" if variant == "close" else "shared_funded_job"
        )
        jc, holder = job.app, job.provider
        assert jc is not None and holder is not None
        # a fresh NFT the provider made; the bought map for the close (its creator could not)
        nft = job.nft if variant == "close" else market.mint(holder, job.cell)
        target, bought = jc.address, variant == "close"
    else:
        job = request.getfixturevalue("prepared_a")
        nft, holder, target, bought = job.nft, job.client, market.tc.address, False
    mid: tuple[TransactionWithSigner, ...] = ()
    caller = holder
    if variant == "receiver":  # the holder keeps the NFT (self-transfer)
        xfer = _axfer(market, holder, holder.address, 1, nft)
    elif variant == "amount":  # nothing moves
        xfer = _axfer(market, holder, target, 0, nft)
    elif variant == "sender":  # the NFT arrives from an accomplice, not from the caller
        mid = (_axfer(market, m, m.address, 0, nft), _axfer(market, holder, m.address, 1, nft))
        xfer = _axfer(market, m, target, 1, nft)
    elif variant == "close":  # the transfer also closes the holder's holding
        xfer = _axfer(market, holder, target, 1, nft, close_assets_to=target)
    else:
        assert variant == "rekey"  # the transfer also hands the holder's account to mallory
        caller = _as(holder, m)
        xfer = twsig(
            transaction.AssetTransferTxn(
                holder.address, suggested(market.algod), target, 1, nft, rekey_to=m.address
            ),
            holder,
        )
    if method == "deliver":
        try:
            _delivery(
                market, job, xfer=xfer, mid=mid, deliver_caller=caller, nft=nft, bought=bought
            )
        finally:
            _assert_funded_untouched(job)
    else:
        try:
            _list(market, caller, xfer, before=mid, prepare=job)
        finally:
            assert market.tc.listing(nft) is None  # the whole group refused
            assert market.asset_amount(holder.address, nft) == 1


@pytest.mark.parametrize("method", NFT_METHODS)
def test_fail_nft_receiver(market: Market, request: pytest.FixtureRequest, method: str) -> None:
    with fails("nft_receiver"):
        _nft_attack(market, request, method, "receiver")


@pytest.mark.parametrize("method", NFT_METHODS)
def test_fail_nft_amount(market: Market, request: pytest.FixtureRequest, method: str) -> None:
    with fails("nft_amount"):
        _nft_attack(market, request, method, "amount")


# list_nft: an accomplice's transfer is impossible there - prepare_listing checks that the
# caller holds the (total 1) NFT and list_nft must follow it at +2 (`list_in_group`)
@pytest.mark.parametrize("method", ["deliver"])
def test_fail_nft_sender(market: Market, request: pytest.FixtureRequest, method: str) -> None:
    with fails("nft_sender"):
        _nft_attack(market, request, method, "sender")


@pytest.mark.parametrize("method", NFT_METHODS)
def test_fail_nft_close_to_zero(
    market: Market, request: pytest.FixtureRequest, method: str
) -> None:
    with fails("nft_close_to_zero"):
        _nft_attack(market, request, method, "close")


@pytest.mark.parametrize("method", NFT_METHODS)
def test_fail_nft_rekey_to_zero(
    market: Market, request: pytest.FixtureRequest, method: str
) -> None:
    with fails("nft_rekey_to_zero"):
        _nft_attack(market, request, method, "rekey")


def test_fail_nft_asset(market: Market, shared_funded_job: Job) -> None:
    """The transfer that starts the review must move the prepared NFT, not a worthless
    look-alike."""
    job = shared_funded_job
    assert job.provider is not None
    nft, other = market.mint(job.provider, job.cell), market.mint(job.provider, job.cell)
    xfer = _axfer(market, job.provider, job.provider.address, 1, other)
    with fails("nft_asset"):
        _delivery(market, job, xfer=xfer, nft=nft)
    _assert_funded_untouched(job)


# -- Job: fund ---------------------------------------------------------------------------------


def _fund_with_rekey(market: Market, job: Job, rekey_of: Any) -> None:
    """[pay client->escrow, appl fund(), rekey txn built by `rekey_of(escrow)`]."""
    jc = job.app
    assert jc is not None
    st = jc.state()
    escrow = market.empty_account()
    fund = _pay(market, job.client, escrow.address, st.price + 3 * ASSET_OPTIN_MBR)
    rekey = twsig(rekey_of(escrow), escrow)
    atc = _atc(fund)
    jc.add_call(atc, job.client, "fund", [], st=st, accounts=[escrow.address])
    atc.add_transaction(rekey)
    try:
        execute(market.algod, atc)
    finally:
        assert jc.state().status == st.status and jc.state().escrow == st.escrow


def test_fail_fund_status_awarded(market: Market, shared_funded_job: Job) -> None:
    """A second fund cannot swap the escrow the Job holds the key of."""
    jc = shared_funded_job.app
    assert jc is not None
    with fails("fund_status_awarded"):
        jc.fund(shared_funded_job.client, market.empty_account())
    assert jc.state().escrow == shared_funded_job.escrow.address  # type: ignore[union-attr]


def test_fail_rekey_self_payment(market: Market, awarded: Job, mallory: Signer) -> None:
    """The rekey transaction may not pay out of the escrow (here 1 Algo to mallory)."""
    sp = suggested(market.algod)
    jc = awarded.app
    assert jc is not None
    with fails("rekey_self_payment"):
        _fund_with_rekey(
            market,
            awarded,
            lambda e: transaction.PaymentTxn(
                e.address, sp, mallory.address, 1_000_000, rekey_to=jc.address
            ),
        )


def test_fail_rekey_amount_zero(market: Market, awarded: Job) -> None:
    sp = suggested(market.algod)
    jc = awarded.app
    assert jc is not None
    with fails("rekey_amount_zero"):
        _fund_with_rekey(
            market,
            awarded,
            lambda e: transaction.PaymentTxn(e.address, sp, e.address, 1, rekey_to=jc.address),
        )


# -- Job: prepare_delivery / deliver -----------------------------------------------------------


def test_fail_deliver_in_group_twice(market: Market, shared_funded_job: Job) -> None:
    """A second prepare_delivery in the same group cannot swap the prepared NFT: the first
    one's +2 is not deliver (`deliver_in_group`; `deliver_once` is behind it)."""
    job = shared_funded_job
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    first, second = market.mint(provider, job.cell), market.mint(provider, job.cell)
    st = jc.state()
    atc = AtomicTransactionComposer()
    for nft in (first, second):
        pay = _pay(market, provider, jc.address, ASSET_OPTIN_MBR, note=b"%d" % nft)
        jc.add_call(atc, provider, "prepare_delivery", [pay, nft], inner=1, st=st)
    with fails("deliver_in_group"):
        execute(market.algod, atc)
    _assert_funded_untouched(job)


def test_fail_deliver_prepared(market: Market, shared_funded_job: Job) -> None:
    """deliver without prepare_delivery (skipping every NFT shape check) is refused; the
    Job is not opted in, so the 'transfer' is the provider's self-transfer."""
    job = shared_funded_job
    jc, provider = job.app, job.provider
    assert jc is not None and provider is not None
    nft = market.mint(provider, job.cell)
    atc = AtomicTransactionComposer()
    xfer = _axfer(market, provider, provider.address, 1, nft)
    jc.add_call(atc, provider, "deliver", [xfer], assets=[nft])
    with fails("deliver_prepared"):
        execute(market.algod, atc)
    _assert_funded_untouched(job)


def _mbr_attack(market: Market, job: Job, pay: TransactionWithSigner, **kw: Any) -> None:
    assert job.provider is not None
    if "nft" not in kw:  # a good NFT: only the payment is bad
        kw["nft"] = market.mint(job.provider, job.cell)
    try:
        _delivery(market, job, pay=pay, **kw)
    finally:
        _assert_funded_untouched(job)


def test_fail_mbr_receiver(market: Market, shared_funded_job: Job, mallory: Signer) -> None:
    job = shared_funded_job
    assert job.provider is not None
    with fails("mbr_receiver"):
        _mbr_attack(market, job, _pay(market, job.provider, mallory.address, ASSET_OPTIN_MBR))


def test_fail_mbr_sender(market: Market, shared_funded_job: Job, mallory: Signer) -> None:
    """Someone else's payment cannot stand for the opt-in MBR the Job refunds to the
    provider at settlement (that would pay the provider from a stranger)."""
    job = shared_funded_job
    assert job.app is not None
    with fails("mbr_sender"):
        _mbr_attack(market, job, _pay(market, mallory, job.app.address, ASSET_OPTIN_MBR))


def test_fail_mbr_rekey_to_zero(market: Market, shared_funded_job: Job, mallory: Signer) -> None:
    job = shared_funded_job
    assert job.app is not None and job.provider is not None
    pay = _pay(market, job.provider, job.app.address, ASSET_OPTIN_MBR, rekey_to=mallory.address)
    with fails("mbr_rekey_to_zero"):
        _mbr_attack(market, job, pay, caller=_as(job.provider, mallory))


def test_fail_mbr_close_to_zero(market: Market, clean_funded: Job, mallory: Signer) -> None:
    """A payment that also closes the provider's account to mallory (the provider holds no
    asset yet, else the protocol refuses the close first); the NFT is anyone's."""
    job = clean_funded
    assert job.app is not None and job.provider is not None
    nft = market.mint(mallory, job.cell)
    pay = _pay(
        market,
        job.provider,
        job.app.address,
        ASSET_OPTIN_MBR,
        close_remainder_to=mallory.address,
        fee=3 * MIN_FEE,
    )
    with fails("mbr_close_to_zero"):
        _mbr_attack(market, job, pay, nft=nft, deliver=False, zero_fees=True)
    assert market.balance(job.provider.address) > 0


def test_fail_mbr_amount(market: Market, shared_funded_job: Job) -> None:
    """The opt-in MBR the Job measures (100_000 here) must be paid in full by the provider."""
    job = shared_funded_job
    assert job.app is not None and job.provider is not None
    pay = _pay(market, job.provider, job.app.address, ASSET_OPTIN_MBR - 1)
    with fails("mbr_amount"):
        _mbr_attack(market, job, pay)


def test_fail_nft_no_freeze(market: Market, shared_funded_job: Job, mallory: Signer) -> None:
    """A freeze address could freeze the client's map after settlement."""
    job = shared_funded_job
    assert job.provider is not None
    nft = _mint(market, job.provider, job.cell, freeze=mallory.address)
    with fails("nft_no_freeze"):
        _delivery(market, job, nft=nft)
    _assert_funded_untouched(job)


def test_fail_nft_url_length(market: Market, shared_funded_job: Job) -> None:
    """`ipfs://#arc3` has the right prefix and suffix but no CID."""
    job = shared_funded_job
    assert job.provider is not None
    nft = market.mint(job.provider, job.cell, url="ipfs://#arc3")
    with fails("nft_url_length"):
        _delivery(market, job, nft=nft)
    _assert_funded_untouched(job)


# -- Job: confirm / claim / reject / collect ---------------------------------------------------


def _assert_delivered(job: Job) -> None:
    assert job.app is not None
    assert job.app.state().status == Status.DELIVERED
    assert job.app.balance() > job.app.state().collateral


def test_fail_client_opted_in(market: Market, delivered: Job) -> None:
    """confirm pushes the NFT to the client: without its opt-in the settlement would pay
    the provider and leave the client without the map."""
    jc = delivered.app
    assert jc is not None
    st = jc.state()
    with fails("client_opted_in"):
        jc.call(
            delivered.client,
            "confirm",
            [5],
            inner=INNER["confirm"],
            **jc.settle_refs(st, delivered.client.address, pioneer=True),
        )
    _assert_delivered(delivered)


def test_fail_claim_after_window_anyone(market: Market, delivered: Job, mallory: Signer) -> None:
    """Anyone may settle a silent client's job (a provider that never claims must not lock
    the escrow, issue 12), but never inside the review window: the client, the provider or
    a stranger all get `claim_after_window`."""
    jc = delivered.app
    assert jc is not None and delivered.provider is not None
    with fails("claim_after_window"):
        jc.claim(delivered.client)
    with fails("claim_after_window"):
        jc.claim(delivered.provider)
    st = jc.state()
    refs = jc.settle_refs(st, mallory.address, pioneer=True)
    refs["accounts"] = [st.client, st.provider]  # a stranger's call: 8 references at most
    with fails("claim_after_window"):
        jc.call(mallory, "claim", [], inner=INNER["claim"], **refs)
    _assert_delivered(delivered)


def test_fail_reject_by_client(market: Market, delivered: Job, mallory: Signer) -> None:
    """A stranger (or the provider) cannot reject a good delivery: it would cost the
    provider its collateral and reputation and the client its map."""
    jc = delivered.app
    assert jc is not None
    for who in (mallory, delivered.provider):
        assert who is not None
        with fails("reject_by_client"):
            jc.reject(who, "griefing")
    _assert_delivered(delivered)


def test_fail_reason_length(market: Market, delivered: Job) -> None:
    jc = delivered.app
    assert jc is not None
    with fails("reason_length"):
        jc.reject(delivered.client, "x" * (MAX_REASON_LEN + 1))
    _assert_delivered(delivered)


def test_fail_reject_status_delivered(market: Market, shared_funded_job: Job) -> None:
    """The client cannot reject before any delivery to take the provider's collateral."""
    jc = shared_funded_job.app
    assert jc is not None
    with fails("reject_status_delivered"):
        jc.reject(shared_funded_job.client, "nothing delivered yet")
    assert jc.state().status == Status.FUNDED


def test_fail_collect_status_settled(market: Market, delivered: Job) -> None:
    """The client cannot collect the NFT before paying (while the review runs)."""
    jc = delivered.app
    assert jc is not None
    with fails("collect_status_settled"):
        jc.collect_nft(delivered.client)  # opt-in + collect_nft in one group
    assert market.asset_amount(jc.address, delivered.nft) == 1
    assert market.asset_amount(delivered.client.address, delivered.nft) is None


def test_fail_collect_by_client(market: Market, settled_b: Job) -> None:
    jc, provider = settled_b.app, settled_b.provider
    assert jc is not None and provider is not None
    st = jc.state()
    with fails("collect_by_client"):
        jc.call(provider, "collect_nft", [], inner=2, st=st, accounts=[st.client], assets=[st.nft])


def test_fail_collect_nft_held(market: Market, settled_b: Job) -> None:
    """A confirmed job already released the NFT: a collect has nothing to take."""
    jc = settled_b.app
    assert jc is not None
    with fails("collect_nft_held"):
        jc.collect_nft(settled_b.client)


# -- Job: create and delete (a rogue creating app) -------------------------------------------


def _job_create_args(market: Market, client: Signer, provider: Signer) -> list[Any]:
    now = market.now()
    cell = fresh_cell()
    return [
        1,
        client.address,
        provider.address,
        client.address,
        5_000_000,
        1_000_000,
        hashlib.sha256(b"spec").digest(),
        cell,
        0,
        now + LONG,  # funding deadline
        60,  # execution window (from funding)
        60,  # review window
        cell_unit_name(cell).encode(),
    ]


def test_fail_create_by_template(market: Market, mallory: Signer) -> None:
    """An account creating a Job from the committed program (a fake job whose provider it
    names) is refused: a Job is only ever created by an app."""
    prog = program("MobJob")
    uints, byts = prog.global_schema
    atc = AtomicTransactionComposer()
    atc.add_method_call(
        app_id=0,
        method=prog.method("create"),
        sender=mallory.address,
        sp=suggested(market.algod),
        signer=mallory.signer,
        method_args=_job_create_args(market, mallory, mallory),
        approval_program=prog.approval,
        clear_program=prog.clear,
        global_schema=transaction.StateSchema(uints, byts),  # type: ignore[no-untyped-call]
        local_schema=transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        extra_pages=prog.extra_pages,
    )
    with fails("create_by_template"):
        execute(market.algod, atc)


def _rogue_teal() -> str:
    """A hostile 'template': creates Jobs from the committed program and deletes any app."""
    job = program("MobJob")
    uints, byts = job.global_schema
    n = len(job.method("create").args) + 1  # the selector and every argument, after our tag
    forward = "\n".join(
        f"txna ApplicationArgs {i}\nitxn_field ApplicationArgs" for i in range(1, n + 1)
    )
    return f"""#pragma version 8
txn ApplicationID
bz done
txn OnCompletion
int NoOp
==
assert
txna ApplicationArgs 0
byte "create"
==
bnz create
txna ApplicationArgs 0
byte "delete"
==
assert
itxn_begin
int appl
itxn_field TypeEnum
txna Applications 1
itxn_field ApplicationID
int DeleteApplication
itxn_field OnCompletion
int 0
itxn_field Fee
itxn_submit
b done
create:
itxn_begin
int appl
itxn_field TypeEnum
byte 0x{job.approval.hex()}
itxn_field ApprovalProgram
byte 0x{job.clear.hex()}
itxn_field ClearStateProgram
int {uints}
itxn_field GlobalNumUint
int {byts}
itxn_field GlobalNumByteSlice
int {job.extra_pages}
itxn_field ExtraProgramPages
{forward}
int 0
itxn_field Fee
itxn_submit
done:
int 1
return
"""


@dataclass
class Rogue:
    app_id: int
    owner: Signer
    job_app: int  # a Job the rogue app created (AWARDED, never funded)


@pytest.fixture(scope="module")
def rogue(market: Market, mallory: Signer) -> Rogue:
    from algosdk.logic import get_application_address

    approval = assemble(_rogue_teal()).program
    clear = assemble("#pragma version 8\nint 1\n").program
    txn = transaction.ApplicationCreateTxn(
        mallory.address,
        suggested(market.algod),
        transaction.OnComplete.NoOpOC,
        approval,
        clear,
        transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        extra_pages=(len(approval) + len(clear) - 1) // 2048,
    )
    res = execute(market.algod, _atc(twsig(txn, mallory)))
    app_id = int(market.algod.pending_transaction_info(res.txids[0])["application-index"])  # type: ignore[index, call-overload]
    execute(market.algod, _atc(_pay(market, mallory, get_application_address(app_id), 5_000_000)))
    # the rogue app creates a look-alike Job naming mallory as client and provider
    method = program("MobJob").method("create")
    values = _job_create_args(market, mallory, mallory)
    args = [b"create", method.get_selector()] + [
        a.type.encode(v)  # type: ignore[union-attr]
        for a, v in zip(method.args, values, strict=True)
    ]
    create = transaction.ApplicationNoOpTxn(
        mallory.address, suggested(market.algod, 1), app_id, app_args=args
    )
    res = execute(market.algod, _atc(twsig(create, mallory)))
    info = market.algod.pending_transaction_info(res.txids[0])
    job_app = int(info["inner-txns"][0]["application-index"])  # type: ignore[index, call-overload]
    return Rogue(app_id=app_id, owner=mallory, job_app=job_app)


def _rogue_delete(market: Market, rogue: Rogue, job_app: int) -> None:
    txn = transaction.ApplicationNoOpTxn(
        rogue.owner.address,
        suggested(market.algod, 2),
        rogue.app_id,
        app_args=[b"delete"],
        foreign_apps=[job_app],
    )
    execute(market.algod, _atc(twsig(txn, rogue.owner)))


def test_fail_delete_when_final(market: Market, rogue: Rogue) -> None:
    """Even its own creating app cannot delete a Job before it is final: a rogue app that
    created a Job (which `create_by_template` allows - any app is a creator) cannot take
    the Job's balance back mid-job. The real Template's close_job checks the job box first
    (`close_when_final`), so only a rogue creator reaches this rule."""
    with fails("delete_when_final"):
        _rogue_delete(market, rogue, rogue.job_app)
    assert JobClient(market.algod, rogue.job_app).state().status == Status.AWARDED


def test_fail_delete_by_template(market: Market, rogue: Rogue, settled_a: Job) -> None:
    """Another app cannot delete a real (final) Job of the Template and sweep its balance."""
    jc = settled_a.app
    assert jc is not None
    with fails("delete_by_template"):
        _rogue_delete(market, rogue, jc.app_id)
    assert jc.balance() > 0 and jc.state().status == Status.SETTLED


# -- the ABI router's own transaction-type check (why the *_type rules are exempt) -------------


def _send_swapped(
    market: Market, atc: AtomicTransactionComposer, index: int, tws: TransactionWithSigner
) -> None:
    """Send `atc`'s group with transaction `index` replaced (algosdk refuses a transaction
    argument of the wrong type, the chain is asked anyway)."""
    group = atc.build_group()
    txns = [t.txn for t in group]
    signers = [t.signer for t in group]
    txns[index], signers[index] = tws.txn, tws.signer
    for t in txns:
        t.group = None
    transaction.assign_group_id(txns)
    signed = [s.sign_transactions([t], [0])[0] for t, s in zip(txns, signers, strict=True)]
    try:
        txid = market.algod.send_transactions(signed)
        transaction.wait_for_confirmation(market.algod, txid, 10)
    except AlgodHTTPError as exc:
        raise map_error(market.algod, exc, {}) from exc


@pytest.mark.parametrize("method", ["request_job", "bid", "prepare_delivery"])
def test_router_checks_txn_argument_type(
    market: Market, request: pytest.FixtureRequest, method: str
) -> None:
    """An asset transfer in place of the payment argument is refused by the router's own
    (unnamed) type assert before the method body runs, so `pay_type`, `collateral_type` and
    `mbr_type` can never fire (exempt in test_rule_coverage)."""
    tc = market.tc
    who = market.accounts(1)[0]
    if method == "request_job":
        atc = AtomicTransactionComposer()
        tc_args = _request_args(market, tc.payment(who, 1_000_000))
        atc.add_method_call(
            app_id=tc.app_id,
            method=tc.prog.method("request_job"),
            sender=who.address,
            sp=suggested(market.algod),
            signer=who.signer,
            method_args=tc_args,
            boxes=[(tc.app_id, job_box_name(tc.job_counter() + 1))],
        )
    elif method == "bid":
        job: Job = request.getfixturevalue("award_ready")
        atc = AtomicTransactionComposer()
        atc.add_method_call(
            app_id=tc.app_id,
            method=tc.prog.method("bid"),
            sender=who.address,
            sp=suggested(market.algod),
            signer=who.signer,
            method_args=[tc.payment(who, 2_000_000), job.job_id, 1_000_000],
            boxes=[(tc.app_id, job_box_name(job.job_id)), (tc.app_id, rep_box_name(who.address))],
        )
    else:
        job = request.getfixturevalue("shared_funded_job")
        jc = job.app
        assert jc is not None and job.provider is not None
        who = job.provider
        atc = AtomicTransactionComposer()
        nft = market.mint(who, job.cell)
        pay = _pay(market, who, jc.address, ASSET_OPTIN_MBR)
        jc.add_call(atc, who, "prepare_delivery", [pay, nft], inner=1)
    # the same position, an asset transfer (the caller's opt-in to some asset) instead
    asset = market.mint(who, fresh_cell())
    with pytest.raises(TransactionRejected) as info:
        _send_swapped(market, atc, 0, _axfer(market, who, who.address, 0, asset))
    assert not isinstance(info.value, RuleViolation), info.value
    assert "assert failed" in info.value.message
