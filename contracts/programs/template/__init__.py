"""TemplateSmartContract: one app per market (thesis 4.2.3, 4.4.3; Algorithm 2 RUNPROCUREMENT).

Clients post job requests (one box per job), robots bid descending prices with collateral,
the winner is awarded a Job contract instance, and settlements feed the on-chain reputation
and the pioneer registry. Resale of registered map NFTs pays the pioneer a commission.

Design choices (see docs/contracts.md):

* **Job instance by inner application create.** The sha256 of the compiled Job program is a
  constant of this program (`mob.contracts.tools.build` compiles the Job TEAL and passes the bytes
  in); the program itself lives in box `c`, written once by the admin with `install_job`
  (the 8 KB program limit left no room for the Job inside the Template) and frozen as soon as
  its hash matches. `award` re-checks the hash before every inner create. So the code a
  winner's collateral is locked into is fixed by this Template's own approval hash: no admin
  can swap it later, there is no separate factory to trust, and the Job can authenticate the
  Template (`Global.caller_app_id`) while the Template authenticates reports from the Job it
  created (app id recorded in the job box).
* **Every argument has a size rule** (`<arg>_len`, `mob.contracts.programs.pyteal_lib.sized`): the ABI
  router does not check the encoded length of static arguments, and boxes are written only
  from values of asserted sizes.
* **Pull over push refunds.** An outbid bidder's collateral, an expired job's box MBR and a
  pioneer's commission are *credited* to the account's reputation box (`refundable`) and
  withdrawn with `withdraw()`. Pushing a payment to an account that closed itself (a payment
  below the minimum balance to an empty account fails) would make the whole bid/buy fail, so
  one account could block every later bidder or buyer. Only the caller itself is paid
  directly (cancel, withdraw, sale proceeds to the seller, whose own closing can only block
  its own sale).
* **Minimum balances are measured, never hard-coded**: each method that creates a box, opts in
  to an asset or creates an app reads `acct_params_get AcctMinBalance` before and after and
  requires the payment to cover the difference (surplus credited back).
* Every rule is `Assert(cond, comment="<rule>")` (`mob.contracts.programs.pyteal_lib.rule`); the clients map
  a failing pc back to that rule name and raise a typed exception.

The methods live one phase a module, each opening with a comment that draws its transaction
group and lists the rules it asserts: `admin` (create, update, delete, set_params,
set_admin, install_job), `auction` (request_job, bid, cancel, expire, award), `registry`
(withdraw, report, check_map, close_job) and `resale` (prepare_listing, list_nft, buy,
delist); `state` holds the global state, the box names and the credit helpers.
Besides the rules its `rules:` line names, every method asserts `<arg>_len` for each of its
application arguments (`pyteal_lib.sized`) and `call_rekey_to_zero`, `fee_bound`
(`pyteal_lib.guard`).
"""

from beaker import Application, BuildOptions

from mob.contracts.constants import AVM_VERSION
from mob.contracts.programs.template import admin, auction, registry, resale
from mob.contracts.programs.template.state import JobProgram, TemplateState, state

__all__ = ["JobProgram", "TemplateState", "build_template"]


def build_template(
    job_approval: bytes, job_clear: bytes, job_uints: int, job_bytes: int
) -> Application:
    """The Template app; the Job program is installed in box `c` and pinned by its sha256."""
    job = JobProgram(job_approval, job_clear, job_uints, job_bytes)
    app = Application(
        "MobTemplate",
        descr="Descending-price job auctions with collateral, reputation and pioneer registry.",
        state=state,
        build_options=BuildOptions(avm_version=AVM_VERSION),
    )
    # the order of registration is the order of the router (and of the ARC-4 methods)
    app.create(admin.create)
    app.update(bare=True)(admin.update)
    app.delete(bare=True)(admin.delete)
    app.external(admin.set_params)
    app.external(admin.set_admin)
    app.external(admin.install_job_method(job))
    app.external(auction.request_job)
    app.external(auction.bid)
    app.external(registry.withdraw)
    app.external(auction.cancel)
    app.external(auction.expire)
    app.external(auction.award_method(job))
    app.external(registry.report)
    app.external(read_only=True)(registry.check_map)
    app.external(registry.close_job)
    app.external(resale.prepare_listing)
    app.external(resale.list_nft)
    app.external(resale.buy)
    app.external(resale.delist)
    return app
