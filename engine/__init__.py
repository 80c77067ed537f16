"""The make-or-buy engine, pure (no I/O): tasks, datasheets, cost model, Algorithms 1 and 2's pricing."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "TaskKind": "mob.core.kinds",
    "Bid": "mob.engine.make_or_buy",
    "CostBreakdown": "mob.engine.cost_model",
    "CostModel": "mob.engine.cost_model",
    "CostParams": "mob.engine.cost_model",
    "Datasheet": "mob.engine.datasheet",
    "EngineError": "mob.engine.errors",
    "LocalBus": "mob.engine.local_market",
    "MakeOrBuyBidder": "mob.engine.make_or_buy",
    "NoBid": "mob.engine.make_or_buy",
    "PriceMatrix": "mob.engine.pricing_matrix",
    "Procurement": "mob.engine.procurement",
    "ProcurementResult": "mob.engine.procurement",
    "Quote": "mob.engine.make_or_buy",
    "SimClock": "mob.engine.local_market",
    "Task": "mob.engine.task",
    "TaskArrays": "mob.engine.pricing_matrix",
    "TaskSpec": "mob.engine.task",
    "get_datasheet": "mob.engine.datasheet",
    "load_datasheets": "mob.engine.datasheet",
    "price_matrix": "mob.engine.pricing_matrix",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
