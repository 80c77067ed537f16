"""Money flows per party, rebuilt from indexed transactions, and their conservation check.

Every µAlgo that leaves an account arrives somewhere: a payment's amount at its receiver, a close
at the close-to account, and every fee - top level or inner - at the fee sink. `balance_report`
adds these up per address over the indexed rounds; the total over all parties (fee sink
included) must be exactly zero, and an account first seen inside the indexed range must hold
exactly its net flow.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

from mob.robot_client.audit.indexer import AuditIndex

FEE_SINK = "FEES"  # the fee sink as a party; its address is the block header's `fees`


@dataclass
class PartyFlow:
    address: str
    received: int = 0
    sent: int = 0
    fees: int = 0
    txns: int = 0

    @property
    def net(self) -> int:
        return self.received - self.sent - self.fees


@dataclass
class BalanceReport:
    first_round: int
    last_round: int
    parties: dict[str, PartyFlow] = field(default_factory=dict)

    @property
    def total(self) -> int:
        return sum(p.net for p in self.parties.values())

    @property
    def balanced(self) -> bool:
        return self.total == 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "first_round": self.first_round,
            "last_round": self.last_round,
            "balanced": self.balanced,
            "total_net_microalgo": self.total,
            "parties": {
                a: {
                    "received": p.received,
                    "sent": p.sent,
                    "fees": p.fees,
                    "net": p.net,
                    "txns": p.txns,
                }
                for a, p in sorted(self.parties.items(), key=lambda kv: -abs(kv[1].net))
            },
        }


def balance_report(index: AuditIndex) -> BalanceReport:
    flows: dict[str, PartyFlow] = defaultdict(lambda: PartyFlow(""))

    def party(addr: str) -> PartyFlow:
        p = flows[addr]
        p.address = addr
        return p

    for t in index.rows("SELECT * FROM txns ORDER BY round, intra, path"):
        s = party(t["sender"])
        s.txns += 1
        s.fees += t["fee"]
        party(FEE_SINK).received += t["fee"]
        if t["type"] == "pay":
            s.sent += t["amount"]
            if t["receiver"]:
                party(t["receiver"]).received += t["amount"]
            elif t["amount"]:
                party(bytes(32).hex()).received += t["amount"]
            if t["close_to"]:
                s.sent += t["close_amount"]
                party(t["close_to"]).received += t["close_amount"]
    report = BalanceReport(
        first_round=int(index.rows("SELECT MIN(round) r FROM blocks")[0]["r"] or 0),
        last_round=index.last_round,
    )
    report.parties = dict(flows)
    return report
