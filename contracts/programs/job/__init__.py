"""JobContract: one app per awarded job (thesis 4.2.3 / 4.4.3, Algorithm 2 "sign; execute;
verify; pay and transfer, else liquidate").

It is created only by the Template (inner application create in `award`), which funds it with
the winner's collateral plus the account minimum balance. The Job then

* waits for the client's escrow: a fresh account funded with the price and **rekeyed to the
  Job app address** in the `fund` group. From then on only this program can move the escrow,
  so paying the provider on confirmation is atomic and needs no further client signature
  (the thesis: "only considered ready for execution once [the contract] receives the rekey
  power");
* receives the map NFT (ARC-3 ASA, total 1) from the provider: one it minted (make), or the
  cell's registered map it bought on the Template's resale market (buy);
* settles exactly once: confirm / claim (provider paid, NFT to client, collateral back),
  reject (NFT back, collateral to client), liquidate (no delivery: collateral to client) or
  lapse (client never funded: collateral back to the provider). Each settlement reports to the
  Template by an inner app call so reputation and the pioneer registry are updated on chain.

Map *content* cannot be checked here (the AVM cannot read IPFS): the client verifies the map
off chain and then confirms or rejects; the contract only checks the NFT's shape.

State machine: AWARDED -> FUNDED -> DELIVERED -> SETTLED | REJECTED ; FUNDED -> LIQUIDATED ;
AWARDED -> LAPSED. The NFT opt-in and its transfer happen in one group (`deliver_in_group`),
so a FUNDED Job never holds an asset the provider could destroy and liquidation always pays
the client. An NFT the client never collects after a settlement goes back to the provider
(or its creator) after the collection window (`return_nft`), so the Job can always be
closed. Every status change is guarded by an assert on the current status, so no transition
can be replayed. No update; delete only by the Template once final and empty.

The methods live one phase a module, each opening with a comment that draws its transaction
group and lists the rules it asserts: `lifecycle` (create, update, delete), `execution`
(fund, prepare_delivery, deliver) and `settlement` (confirm, claim, collect_nft, return_nft,
reject, liquidate); `state` holds the global state and the shared effects.
Besides the rules its `rules:` line names, every method asserts `<arg>_len` for each of its
application arguments (`pyteal_lib.sized`) and `call_rekey_to_zero`, `fee_bound`
(`pyteal_lib.guard`).
"""

from beaker import Application, BuildOptions

from mob.contracts.constants import AVM_VERSION
from mob.contracts.programs.job import execution, lifecycle, settlement
from mob.contracts.programs.job.state import JobState, state

__all__ = ["JobState", "app", "state"]

app = Application(
    "MobJob",
    descr="Escrowed execution of one awarded job (collateral, rekeyed escrow, NFT delivery).",
    state=state,
    build_options=BuildOptions(avm_version=AVM_VERSION),
)

# the order of registration is the order of the router (and of the ARC-4 methods)
create = app.create(lifecycle.create)
update = app.update(bare=True)(lifecycle.update)
delete = app.delete(bare=True)(lifecycle.delete)
fund = app.external(execution.fund)
prepare_delivery = app.external(execution.prepare_delivery)
deliver = app.external(execution.deliver)
confirm = app.external(settlement.confirm)
claim = app.external(settlement.claim)
collect_nft = app.external(settlement.collect_nft)
return_nft = app.external(settlement.return_nft)
reject = app.external(settlement.reject)
liquidate = app.external(settlement.liquidate)
