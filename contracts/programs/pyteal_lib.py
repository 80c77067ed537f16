"""Small PyTeal building blocks shared by the Template and Job programs.

Every helper that checks something does it with `Assert(cond, comment=<rule>)`; the rule name
ends up as a `// <rule>` comment on the TEAL `assert` line, which the clients map back from the
failing pc to a typed exception (see `mob.contracts.errors`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from inspect import get_annotations, signature
from typing import Any

from pyteal import (
    AccountParam,
    And,
    Assert,
    Btoi,
    Bytes,
    Concat,
    Expr,
    Extract,
    ExtractUint16,
    Global,
    Gtxn,
    InnerTxnBuilder,
    Int,
    Itob,
    Len,
    Log,
    MaybeValue,
    OnComplete,
    Seq,
    Txn,
    TxnField,
    TxnType,
    abi,
)
from pyteal import App as PtApp

from mob.contracts.constants import MAX_FEE_MULTIPLE, BoxLayout, Status
from mob.contracts.events import selector

NOW = Global.latest_timestamp()
SELF = Global.current_application_address()


def S(status: Status) -> Expr:
    """A job status as a TEAL integer."""
    return Int(status.value)


def val(mv: MaybeValue) -> Expr:
    """The value of a `MaybeValue` (an absent one reads as its zero value)."""
    return Seq(mv, mv.value())


def exists(mv: MaybeValue) -> Expr:
    """Whether a `MaybeValue` is present (a box, an asset holding, ...)."""
    return Seq(mv, mv.hasValue())


def min_balance() -> Expr:
    """The app account's current minimum balance (measured, never hard-coded)."""
    return val(AccountParam.minBalance(SELF))


def rule(cond: Expr, name: str) -> Expr:
    """One named rule: the only way the contracts reject an action on purpose."""
    return Assert(cond, comment=name)


def emit(event: str, *parts: Expr) -> Expr:
    """ARC-28 log: 4-byte selector then the static ABI encoding of the arguments."""
    return Log(Concat(Bytes(selector(event)), *parts))


def abi_string(value: Expr) -> Expr:
    """ABI encoding of a dynamic string (uint16 length + bytes), used as a lone tail."""
    return Concat(Extract(Itob(Len(value)), Int(6), Int(2)), value)


def get_u64(box: Expr, layout: BoxLayout, field: str) -> Expr:
    return Btoi(PtApp.box_extract(box, Int(layout.offset(field)), Int(8)))


def get_bytes(box: Expr, layout: BoxLayout, field: str) -> Expr:
    return PtApp.box_extract(box, Int(layout.offset(field)), Int(layout.size(field)))


def set_u64(box: Expr, layout: BoxLayout, field: str, value: Expr) -> Expr:
    return PtApp.box_replace(box, Int(layout.offset(field)), Itob(value))


def set_bytes(box: Expr, layout: BoxLayout, field: str, value: Expr) -> Expr:
    return PtApp.box_replace(box, Int(layout.offset(field)), value)


def check_plain_txn(txn: Any, prefix: str) -> Expr:
    """A transaction the contract does not mean to rekey or close: both fields must be zero."""
    t = txn  # abi.Transaction.get() or Gtxn[i]
    return Seq(
        rule(t.rekey_to() == Global.zero_address(), f"{prefix}_rekey_to_zero"),
        rule(
            t.close_remainder_to() == Global.zero_address(),
            f"{prefix}_close_to_zero",
        ),
    )


def check_incoming_payment(pay: Any, sender: Expr, prefix: str = "pay") -> Expr:
    """Incoming payment: type, receiver = app address, sender = caller, no rekey, no close."""
    p = pay
    return Seq(
        rule(p.type_enum() == TxnType.Payment, f"{prefix}_type"),
        rule(
            p.receiver() == SELF,
            f"{prefix}_receiver",
        ),
        rule(p.sender() == sender, f"{prefix}_sender"),
        check_plain_txn(p, prefix),
    )


def inner(*fields: tuple[TxnField, Expr | None]) -> Expr:
    """One inner transaction with `fields` in the given order (their TEAL order); a field
    whose value is None is left out."""
    return InnerTxnBuilder.Execute({f: v for f, v in fields if v is not None})


def pay(receiver: Expr, amount: Expr, sender: Expr | None = None) -> Expr:
    """Inner payment with fee 0: the caller's outer fee pays (fee pooling), never the app."""
    return inner(
        (TxnField.type_enum, TxnType.Payment),
        (TxnField.receiver, receiver),
        (TxnField.amount, amount),
        (TxnField.fee, Int(0)),
        (TxnField.sender, sender),
    )


def close_account(sender: Expr, receiver: Expr) -> Expr:
    """Final close of `sender` (the app or the rekeyed escrow) to a fixed receiver."""
    return inner(
        (TxnField.type_enum, TxnType.Payment),
        (TxnField.sender, sender),
        (TxnField.receiver, receiver),
        (TxnField.amount, Int(0)),
        (TxnField.close_remainder_to, receiver),
        (TxnField.fee, Int(0)),
    )


def asset_send(asset: Expr, receiver: Expr, amount: Expr, close_to: Expr | None = None) -> Expr:
    return inner(
        (TxnField.type_enum, TxnType.AssetTransfer),
        (TxnField.xfer_asset, asset),
        (TxnField.asset_receiver, receiver),
        (TxnField.asset_amount, amount),
        (TxnField.fee, Int(0)),
        (TxnField.asset_close_to, close_to),
    )


def opt_in_asset(asset: Expr) -> Expr:
    return asset_send(asset, SELF, Int(0))


def guard() -> Expr:
    """Opens every method: the app call itself must not rekey its sender, and its fee is
    bounded (a mis-built group must not burn the caller's Algos; inner fees are always 0 and
    paid by this outer fee). Also what tealer's rekey-to / missing-fee-check look for."""
    return Seq(
        rule(Txn.rekey_to() == Global.zero_address(), "call_rekey_to_zero"),
        rule(Txn.fee() <= Global.min_txn_fee() * Int(MAX_FEE_MULTIPLE), "fee_bound"),
    )


def next_call_is(method_signature: str, name: str, offset: int = 2) -> Expr:
    """Rule `name`: the transaction `offset` places after this one is a NoOp call of
    `method_signature` on this app (a two-call method must never run alone). Two asserts:
    TEAL's `&&` evaluates both sides, and `gtxns` past the group's end (or its argument 0 of
    a transaction without one) would panic unnamed."""
    from algosdk import abi as sdk_abi

    sel = sdk_abi.Method.from_signature(method_signature).get_selector()
    i = Txn.group_index() + Int(offset)
    t = Gtxn[i]
    return Seq(
        rule(i < Global.group_size(), name),
        rule(
            And(
                t.type_enum() == TxnType.ApplicationCall,
                t.application_id() == Global.current_application_id(),
                t.on_completion() == OnComplete.NoOp,
                t.application_args.length() > Int(0),
            ),
            name,
        ),
        rule(t.application_args[0] == Bytes(sel), name),
    )


def arg_rule_name(arg: str) -> str:
    """Name of the rule that checks the encoded size of ABI argument `arg` (read back by
    `mob.contracts.tools.arg_audit` from the committed TEAL: the convention is the single source)."""
    return f"{arg}_len"


def arg_size_rules(fn: Callable[..., Expr]) -> list[Expr]:
    """One rule `<arg>_len` per application argument of the ABI method `fn`, derived from its
    annotations: the ABI router does not check the encoded length of static arguments
    (`byte[N]`, `address`; a short `uint64` is accepted by `btoi`, a long reference index by
    `getbyte`), so a `byte[32]` of 33+ bytes would be stored as is. Static types must have
    their exact size; a dynamic string's uint16 length prefix must match its bytes."""
    out: list[Expr] = []
    index = 1  # application argument 0 is the selector; transaction args are not in the list
    annotations = get_annotations(fn)
    for name in signature(fn).parameters:
        if name == "output":
            continue
        spec = abi.type_spec_from_annotation(annotations[name])
        if isinstance(spec, abi.TransactionTypeSpec):
            continue
        raw = Txn.application_args[index]
        index += 1
        if isinstance(spec, abi.ReferenceTypeSpec):
            size: Expr = Int(1)  # uint8 index into the foreign arrays
        elif spec.is_dynamic():
            size = ExtractUint16(raw, Int(0)) + Int(2)
        else:
            size = Int(spec.byte_length_static())
        out.append(rule(Len(raw) == size, arg_rule_name(name)))
    if index > 16:  # more than 15 app args: the router packs the tail into a tuple
        raise ValueError(f"{fn.__name__}: too many arguments for per-argument size rules")
    return out


def sized(fn: Callable[..., Expr]) -> Callable[..., Expr]:
    """Decorator (under `@app.external` / `@app.create`): the method first asserts the encoded
    size of every application argument (`arg_size_rules`), then runs its body."""
    rules = arg_size_rules(fn)

    @functools.wraps(fn)
    def body(*args: Any, **kwargs: Any) -> Expr:
        return Seq(*rules, fn(*args, **kwargs)) if rules else fn(*args, **kwargs)

    return body
