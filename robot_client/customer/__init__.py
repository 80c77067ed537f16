"""The customer: ordering a task end to end (thesis Algorithm 2, journalled).

`order` (what is ordered), `auction` (announcing it, following its bids), `review` (verifying
a delivery and deciding), `reauction` (re-requesting a failed job), `record` (the order's journal and what it records), `intents` (each
chain step recorded, sent and retried through that journal), `run` (the journalled Algorithm 2,
`OrderRun`, the only implementation) and `buyer` (the client's sessions, placing and resuming
orders).
"""

from mob.robot_client.customer.auction import BidNotices, BidSeen, BidWatch
from mob.robot_client.customer.buyer import Buyer
from mob.robot_client.customer.order import OrderRequest, cell_at
from mob.robot_client.customer.reauction import Attempt, RetryPolicy
from mob.robot_client.customer.record import (
    CRASH_ENV,
    OrderRecord,
    OrderResult,
    OrderStatus,
    Progress,
    check_order_name,
    default_order_name,
    list_orders,
    open_order_journal,
    read_order,
)
from mob.robot_client.customer.review import Policy, verify_delivery
from mob.robot_client.customer.run import Decide, OrderRun

__all__ = [
    "CRASH_ENV",
    "Attempt",
    "BidNotices",
    "BidSeen",
    "BidWatch",
    "Buyer",
    "Decide",
    "OrderRecord",
    "OrderRequest",
    "OrderResult",
    "OrderRun",
    "OrderStatus",
    "Policy",
    "Progress",
    "RetryPolicy",
    "cell_at",
    "check_order_name",
    "default_order_name",
    "list_orders",
    "open_order_journal",
    "read_order",
    "verify_delivery",
]
