"""Configuration of one robot daemon (what `mob robot run` flags become)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

#: Where the demo lander stands (selenographic degrees); robots and cells are placed around it.
DEFAULT_LANDER = (-43.3, -11.2)

#: Deliberate misbehaviour for the fault tests: `never-deliver` bids (at `floor_margin`, which
#: may be negative, i.e. below cost) and then never executes; `crash-after-funded` exits hard
#: (as a kill -9 would) when its job is funded; `crash-after-buy` exits hard once per job right
#: after its purchase of a listed map confirmed, before it noted the asset anywhere but in the
#: journal. The daemon reads it only through `mob.robot_client.robot.failpoints`.
Fault = Literal["none", "never-deliver", "crash-after-funded", "crash-after-buy"]


CheckedKind = Literal["map", "image", "process"]

#: How a robot bids in a job's auction. `descending` (the default): its first bid at PRICE(C),
#: then one contract step under the best rival down to its floor - the continuous lower bids of
#: thesis section 4.3 (line ~1157). `once`: Algorithm 1 as its pseudo-code reads - one bid at
#: PRICE(C) before the deadline, none if a lower bid is already on chain; the winner and price
#: then no longer depend on which robot's bid reaches the chain first (`mob demo`'s default).
Bidding = Literal["descending", "once"]

#: How a robot avoids bids that a rival's simultaneous bid would make the chain refuse: `none`
#: (the thesis: it does not) or `listen` (`bid_intents`: announce, and hold behind an announced
#: rival, at most `intent_hold_s` per job state).
Contention = Literal["none", "listen"]


class RelayPolicy(BaseModel):
    """What a robot pays and asks for when it hires a relay (thesis future work: the relay
    point BackPropagation finds becomes a RELAY job on the Template)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    reserve_microalgo: int = Field(gt=0, le=10**15, description="the RELAY job's reserve price")
    hold_s: float = Field(gt=0, le=86_400 * 30, description="simulated s the relay holds its point")
    bid_window_s: int = Field(default=10, ge=3, le=3600)
    exec_window_s: int = Field(default=420, ge=30, le=86_400)
    review_window_s: int = Field(default=240, ge=10, le=86_400)
    max_wait_s: float = Field(
        default=300.0,
        gt=0,
        le=86_400,
        description="wall s the drive waits for its RELAY job to be funded before going alone",
    )
    kinds: list[CheckedKind] = Field(
        default_factory=lambda: list[CheckedKind](["map", "image"]),
        min_length=1,
        description="won tasks whose goal is checked for reach",
    )


class SubJobPolicy(BaseModel):
    """How a robot asks for, and places, sub-jobs (Algorithm 1 hybrid mode, `sub_jobs`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    quote_window_s: float = Field(
        default=2.0, gt=0, le=60, description="wall s a bidder waits for quotes after asking"
    )
    bid_window_s: int = Field(default=8, ge=3, le=3600, description="the sub-job's bid window")
    exec_window_s: int = Field(
        default=600, ge=10, le=86_400, description="longest execution window of a sub-job"
    )
    review_window_s: int = Field(default=30, ge=10, le=86_400)
    answer: bool = Field(default=True, description="quote the parts others ask for")


class DaemonConfig(BaseModel):
    """Everything a robot daemon needs; JSON-serialisable so it can be handed to a process."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    datasheet: str = Field(min_length=1, description="datasheet name, e.g. j100_0003")
    datasheet_file: Path | None = Field(
        default=None,
        description="JSON list of datasheets to take `datasheet` from (default: the shipped "
        "ones, thesis Tables 4.7 and 6.4)",
    )
    key_file: Path = Field(description="25-word mnemonic of the robot owner's account")
    state_dir: Path = Field(description="journal, publish journal and status.json live here")
    start: tuple[float, float] | None = Field(
        default=None, description="(lat, lon) start position; default the lander"
    )
    lander: tuple[float, float] = DEFAULT_LANDER
    app_id: int | None = Field(
        default=None, ge=1, description="Template app id; default the deployment"
    )
    algod_server: str | None = None
    algod_token: str | None = None
    ipfs_api: str | None = Field(default=None, description="IPFS RPC URL; default the running node")
    mesh_connect: list[str] = Field(default_factory=list, description="Zenoh endpoints")
    mesh_listen: list[str] = Field(default_factory=list)
    time_scale: float = Field(
        default=1.0,
        gt=0,
        le=10_000,
        description="simulated seconds per wall second while executing",
    )
    poll_s: float = Field(default=0.5, gt=0, le=30, description="chain poll interval")
    award_grace_s: float = Field(
        default=3.0,
        ge=0,
        description="after the bid deadline, wait this long for the client to award",
    )
    capacity: int = Field(
        default=1,
        ge=1,
        le=16,
        description="auctions led + jobs won at once (thesis robots do one task)",
    )
    margin: float = Field(default=0.2, ge=0, le=10, description="profit margin of the first bid")
    floor_margin: float = Field(
        default=0.0, ge=-0.99, le=10, description="re-bid floor = cost x (1 + floor_margin)"
    )
    bidding: Bidding = Field(
        default="descending",
        description="descending: re-bid one step under the best rival down to the floor; "
        "once: a single bid at the first price (Algorithm 1)",
    )
    contention: Contention = Field(
        default="none",
        description="none: bid as soon as the auction state calls for it (the thesis); "
        "listen: announce each bid on the mesh just before sending it and hold one that a "
        "rival announced first would make the chain refuse (`bid_intents`, needs the mesh)",
    )
    intent_hold_s: float = Field(
        default=3.0, gt=0, le=60, description="listen: the longest a bid waits per job state"
    )
    intent_listen_s: float = Field(
        default=0.0,
        ge=0,
        le=30,
        description="listen: the longest wait between announcing a bid and sending it, so that "
        "a rival who announced a lower one at about the same time is heard first and ours held; "
        "a bid waits this x its price / the reserve, so cheaper bids go first (0: send at once)",
    )
    service_radius_m: float | None = Field(
        default=None,
        gt=0,
        le=10_000_000,
        description="decline, unpriced, a job whose cell centre is farther than this from the "
        "robot (its operating area); None: every cell (the thesis's robots price every job)",
    )
    usd_per_algo: float = Field(default=0.2, gt=0, description="exchange rate used for pricing")
    terrain_seed: int = Field(default=0, ge=0)
    fault: Fault = "none"
    position_socket: Path | None = Field(
        default=None,
        description="mesh emulator's positions socket: report where the drive is, 4 Hz",
    )
    mesh_host: str | None = Field(
        default=None,
        pattern=r"^[a-z][a-z0-9]{0,7}$",
        description="this robot's host name in the emulated mesh (with position_socket)",
    )

    scenario: Path | None = Field(
        default=None,
        description="mesh scenario file (.toml/.json): drive on its DEM (around its ridges) "
        "and, with `relay`, plan relays with its radio",
    )
    sub_jobs: SubJobPolicy = Field(
        default_factory=SubJobPolicy,
        description="asking for and answering sub-job quotes over the mesh",
    )
    relay: RelayPolicy | None = Field(
        default=None,
        description="hire a relay on the market when a won task's goal is out of reach "
        "(needs `scenario`)",
    )

    @field_validator("scenario")
    @classmethod
    def _scenario(cls, v: Path | None) -> Path | None:
        if v is not None:
            from mob.simulation.emulation.scenario import load_scenario
            from mob.simulation.errors import SimulationError

            try:
                load_scenario(v)
            except SimulationError as exc:
                raise ValueError(str(exc)) from None
        return v

    @model_validator(mode="after")
    def _datasheet_known(self) -> DaemonConfig:
        from mob.engine.errors import EngineError

        try:
            self.robot_datasheet()
        except EngineError as exc:
            raise ValueError(str(exc)) from None
        return self

    def robot_datasheet(self) -> Any:
        """The robot's `Datasheet`: `datasheet` among the shipped ones or `datasheet_file`'s."""
        return resolve_datasheet(self.datasheet, self.datasheet_file)

    @model_validator(mode="after")
    def _relay_needs_scenario(self) -> DaemonConfig:
        if self.relay is not None and self.scenario is None:
            raise ValueError("relay planning needs a scenario (its DEM and radio)")
        return self

    @model_validator(mode="after")
    def _position_report(self) -> DaemonConfig:
        if (self.position_socket is None) != (self.mesh_host is None):
            raise ValueError("position_socket and mesh_host go together")
        return self

    @field_validator("start", "lander")
    @classmethod
    def _latlon(cls, v: tuple[float, float] | None) -> tuple[float, float] | None:
        if v is not None and not (-90 <= v[0] <= 90 and -180 <= v[1] <= 180):
            raise ValueError(f"({v[0]}, {v[1]}) is not a lat, lon pair in degrees")
        return v


def resolve_datasheet(name: str, path: Path | None = None) -> Any:
    """Datasheet `name`, shipped or from the JSON list at `path`: `UnknownDatasheetError` when
    the name is not there, `DatasheetError` when the file is unreadable or invalid."""
    from mob.engine.datasheet import get_datasheet, load_datasheets
    from mob.engine.errors import UnknownDatasheetError

    if path is None:
        return get_datasheet(name)
    sheets = load_datasheets(path)
    if name not in sheets:
        raise UnknownDatasheetError(
            f"datasheet {name!r} is not in {path}; it has: {', '.join(sorted(sheets))}"
        )
    return sheets[name]


def parse_latlon(text: str, field: str = "start") -> tuple[float, float]:
    """'LAT,LON' -> (lat, lon), naming the field on bad input."""
    from mob.robot_client.errors import DaemonError

    try:
        lat_s, lon_s = text.split(",")
        lat, lon = float(lat_s), float(lon_s)
    except ValueError:
        raise DaemonError(f"{field}: expected LAT,LON in degrees, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise DaemonError(f"{field}: {text!r} is outside lat [-90, 90], lon [-180, 180]")
    return lat, lon
