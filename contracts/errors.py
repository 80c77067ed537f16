"""Errors raised by the `contracts` package: one base class, leaves mix in stdlib types.

A transaction the contracts refuse on purpose fails an `Assert(..., comment="<rule>")`. The
clients map the failing pc back to that rule (TEAL source map) and raise `RuleViolation` - or,
when the rule has a dedicated class below (`rule_error` looks it up by name), that subclass -
so callers can `except BidStepError` or read `.rule`.
"""

from __future__ import annotations

from mob.core.errors import MobError
from mob.core.errors import NotFoundError as CoreNotFoundError


class ContractsError(MobError):
    """Base class of every error the `contracts` package raises on purpose."""


class BuildError(ContractsError, RuntimeError):
    """The contracts could not be built (TEAL assembly failed, program too large)."""


class ConfigError(ContractsError, ValueError):
    """Bad client configuration or input (names the field)."""


class NotFoundError(ContractsError, CoreNotFoundError):
    """An app, box or deployment record does not exist."""


class PriceError(ContractsError, ValueError):
    """A client-side price bound would be exceeded (nothing was signed)."""


class TransactionRejected(ContractsError, RuntimeError):
    """algod refused a group for a reason other than a named rule (fee, balance, protocol)."""

    def __init__(self, message: str, *, txid: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.txid = txid


class RuleViolation(TransactionRejected):
    """A contract rule failed: `rule` is the assert comment, `line` the TEAL source line."""

    rule_name: str = ""

    def __init__(
        self,
        rule: str,
        *,
        app: str,
        app_id: int,
        pc: int,
        line: int,
        message: str,
        txid: str | None = None,
    ) -> None:
        super().__init__(f"{app} rule '{rule}' failed (app {app_id}, pc {pc}, TEAL line {line})")
        self.rule = rule
        self.app = app
        self.app_id = app_id
        self.pc = pc
        self.line = line
        self.raw_message = message
        self.txid = txid


# One class per rule the tests and callers care about most; every other rule still raises
# `RuleViolation` with `.rule` set. `rule_error(name)` returns the most specific class.
class BidStepError(RuleViolation):
    rule_name = "bid_step"


class BidBeforeDeadlineError(RuleViolation):
    rule_name = "bid_before_deadline"


class BidWithinReserveError(RuleViolation):
    rule_name = "bid_within_reserve"


class BidNotClientError(RuleViolation):
    rule_name = "bid_not_client"


class CollateralAmountError(RuleViolation):
    rule_name = "collateral_amount"


class JobOpenError(RuleViolation):
    rule_name = "job_open"


class PayCoversMbrError(RuleViolation):
    rule_name = "pay_covers_mbr"


class AwardAfterDeadlineError(RuleViolation):
    rule_name = "award_after_deadline"


class FundByClientError(RuleViolation):
    rule_name = "fund_by_client"


class RekeyToAppError(RuleViolation):
    rule_name = "rekey_to_app"


class EscrowBalanceError(RuleViolation):
    rule_name = "escrow_balance"


class DeliverBeforeDeadlineError(RuleViolation):
    rule_name = "deliver_before_deadline"


class ConfirmByClientError(RuleViolation):
    rule_name = "confirm_by_client"


class ClaimAfterWindowError(RuleViolation):
    rule_name = "claim_after_window"


class LiquidateAfterDeadlineError(RuleViolation):
    rule_name = "liquidate_after_deadline"


class RefundPositiveError(RuleViolation):
    rule_name = "refund_positive"


class NoUpdateError(RuleViolation):
    rule_name = "no_update"


class NoDeleteError(RuleViolation):
    rule_name = "no_delete"


def _subclasses(cls: type[RuleViolation]) -> list[type[RuleViolation]]:
    out: list[type[RuleViolation]] = []
    for sub in cls.__subclasses__():
        out.append(sub)
        out.extend(_subclasses(sub))
    return out


def rule_error(rule: str) -> type[RuleViolation]:
    """The exception class for `rule`: its dedicated subclass, else `RuleViolation`."""
    for sub in _subclasses(RuleViolation):
        if sub.rule_name == rule:
            return sub
    return RuleViolation
