"""What a client orders: one task (thesis 4.4.3 job request) and the job spec it pins.

Kept apart from the run so that everything that only *describes* an order - the CLI's flags,
the demo's task plan, the journal's record of it - reads it without the chain machinery; the
spec bytes defined here are what robots read from IPFS and what the verifier checks against.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import h3
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from mob.contracts.clients.template_client import JobRequest
from mob.engine.task import SPLITTABLE, H3Cell, Kind, TaskKind
from mob.robot_client.chain.market import CHAIN_KIND

TASK_RESOLUTION = 12  # `MoonGrid`'s default: the cells robots cover and map


class OrderRequest(BaseModel):
    """One task a client orders (thesis 4.4.3 job request)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    kind: Kind = TaskKind.MAP
    cell: H3Cell = Field(description="H3 cell id on the Moon (res 12 ~ 3 m edge)")
    reserve_microalgo: int = Field(gt=0, le=10**15)
    min_price_microalgo: int = Field(
        default=0,
        ge=0,
        le=10**15,
        description="lowest bid the Template accepts (0: the client default, reserve / 20)",
    )
    bid_window_s: int = Field(default=20, ge=1, le=30 * 86_400)
    exec_window_s: int = Field(default=300, ge=1, le=30 * 86_400)
    review_window_s: int = Field(default=60, ge=1, le=30 * 86_400)
    metres_per_pixel: float | None = Field(default=None, gt=0)
    sensors: tuple[str, ...] = ()
    hold_s: float | None = Field(
        default=None,
        gt=0,
        le=30 * 86_400,
        description="relay / image / process: how long to stay (simulated s); default the "
        "robot's datasheet",
    )

    parts: tuple[Kind, ...] = Field(
        default=(),
        description="parts a robot may buy from another robot as a sub-job (Algorithm 1 "
        "SUBDIVIDE): `image` for a process job",
    )
    invited: str = Field(
        default="",
        description="a sub-job: the only robot whose bid the job takes (the one that quoted it)",
    )
    parent_job: int | None = Field(
        default=None, ge=1, description="a sub-job: the job it is a part of (in the spec)"
    )
    quote: str = Field(
        default="",
        max_length=4096,
        description="a sub-job: the invited robot's signed Zenoh quote, base64 (in the spec)",
    )

    @field_validator("cell")
    @classmethod
    def _task_resolution(cls, v: str) -> str:
        # robots plan, cover and map cells of the task grid; a coarser one (resolution 0 is
        # 1/122 of the Moon) would post a job nobody can do
        res = h3.get_resolution(v)
        if res != TASK_RESOLUTION:
            raise ValueError(
                f"{v} is a resolution-{res} cell; tasks are resolution-{TASK_RESOLUTION} "
                "cells (~3 m edge): `mob grid cell --lat LAT --lon LON` gives one"
            )
        return v

    @model_validator(mode="after")
    def _hold(self) -> OrderRequest:
        if self.hold_s is not None and self.kind is TaskKind.MAP:
            raise ValueError("hold_s: only for relay, image and process jobs")
        return self

    @model_validator(mode="after")
    def _parts(self) -> OrderRequest:
        allowed = SPLITTABLE.get(self.kind, ())
        for k in self.parts:
            if k not in allowed:
                can = "; ".join(f"{a.value} into {', '.join(b.value for b in p)}"
                                for a, p in SPLITTABLE.items())  # fmt: skip
                raise ValueError(
                    f"parts: a {self.kind.value} job cannot be split into {k.value} "
                    f"(splittable: {can})"
                )
        if len(set(self.parts)) != len(self.parts):
            raise ValueError("parts: each part once")
        return self

    @model_validator(mode="after")
    def _sub_job(self) -> OrderRequest:
        from algosdk.encoding import is_valid_address

        if self.invited and not is_valid_address(self.invited):
            raise ValueError(f"invited: not an Algorand address: {self.invited!r}")
        if (self.quote or self.parent_job is not None) and not self.invited:
            raise ValueError("invited: a sub-job (parent_job, quote) names its invited robot")
        return self

    def spec_bytes(self) -> bytes:
        """The canonical job spec robots read from IPFS and the verifier checks against."""
        spec: dict[str, Any] = {"cell": self.cell, "kind": self.kind.value}
        if self.metres_per_pixel is not None:
            spec["metres_per_pixel"] = self.metres_per_pixel
        if self.sensors:
            spec["sensors"] = list(self.sensors)
        if self.hold_s is not None:
            spec["hold_s"] = self.hold_s
        if self.parts:
            spec["parts"] = [k.value for k in self.parts]
        if self.parent_job is not None:
            spec["parent_job"] = self.parent_job
        if self.quote:
            spec["quote"] = self.quote
        return json.dumps(spec, sort_keys=True, separators=(",", ":")).encode()

    def spec_hash(self) -> bytes:
        """sha256 of `spec_bytes`: the job box's `spec_hash`."""
        return hashlib.sha256(self.spec_bytes()).digest()

    def job_request(self, spec_cid: str, now: int, excluded: tuple[str, ...] = ()) -> JobRequest:
        """The Template's `request_job` arguments, windows counted from chain time `now`;
        `excluded`: bidders the job refuses (a re-auction's failed robots)."""
        return JobRequest(
            kind=CHAIN_KIND[self.kind],
            cell=h3.str_to_int(self.cell),
            spec_hash=self.spec_hash(),
            spec_cid=spec_cid,
            reserve=self.reserve_microalgo,
            min_price=self.min_price_microalgo,
            bid_deadline=now + self.bid_window_s,
            exec_deadline=now + self.bid_window_s + self.exec_window_s,
            review_window=self.review_window_s,
            excluded=excluded,
            invited=self.invited,
        )


def cell_at(lat: float, lon: float, res: int = 12) -> str:
    """The H3 cell (resolution `res`) of a point on the Moon (`mob order run --at`)."""
    from mob.goldberg import MoonGrid

    return MoonGrid().cell(lat, lon, res)
