"""Robot datasheets (thesis Table 4.7 and Table 6.4) as validated pydantic models.

The shipped data lives in `engine/data/datasheets.json`. Table 4.7 is OCR-damaged in the
thesis text (mirrored digits); every value that had to be read rather than copied is listed in
the datasheet's `reconstructed` mapping, field -> what the OCR printed and why we read it so.
Table 6.4 only gives speed, sensors and role; the cost fields of those four robots come from the
Table 4.7 robot of the same platform (Husky A200 -> a200_0001, Jackal J100 -> j100_0002).
"""

from __future__ import annotations

import json
import logging
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from mob.engine.errors import DatasheetError, UnknownDatasheetError

log = logging.getLogger(__name__)

SECONDS_PER_DAY = 86_400.0


class AntennaSpec(BaseModel):
    """Antenna of a robot (thesis Tables 6.1 and 6.3)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    transmit_power_w: float = Field(gt=0, description="P_t, W")
    gain: float = Field(gt=0, description="linear antenna gain")
    height_m: float = Field(gt=0, description="antenna height above ground, m")
    wavelength_m: float = Field(gt=0, description="carrier wavelength, m (0.125 m at 2.4 GHz)")


class Datasheet(BaseModel):
    """Everything a robot knows about itself to price a task (thesis Tables 4.4, 4.7, 6.4)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1, max_length=64)
    source: str = Field(default="user", description="where the values come from")
    size: Literal["small", "medium", "large"] = "medium"
    description: str = ""
    spawn_s: float = Field(ge=0, description="time after the scenario start the robot appears")
    energy_per_m: float = Field(ge=0, description="E_d, energy per metre driven (W/m = J/m)")
    f_e: float = Field(ge=0, description="F_E, energy cost rate, $ per W s")
    lifetime_days: float = Field(gt=0, description="L, expected lifespan in days")
    p_u: float = Field(ge=1.0, description="P_u, navigation-uncertainty factor")
    speed_m_s: float = Field(gt=0, description="V, average speed, m/s")
    c_t: float = Field(ge=0, description="C_T, time cost rate used as F_T, $ per s")
    hyperspectral: bool = Field(description="carries the hyperspectral camera imaging needs")
    picture_power_w: float = Field(ge=0, description="power drawn while imaging, W")
    picture_time_s: float = Field(ge=0, description="default stationary time of an image, s")
    processing_power_w: float = Field(ge=0, description="power drawn while processing, W")
    processing_time_s: float = Field(ge=0, description="default stationary time of processing, s")
    relay_power_w: float = Field(
        default=0.063,
        ge=0,
        description="power drawn while relaying (radio transmit power of Table 6.3), W",
    )
    sensors: tuple[str, ...] = ()
    role: str = ""
    map_resolution_m: float = Field(
        default=0.05, gt=0, description="finest map resolution the robot produces, m/pixel"
    )
    antenna: AntennaSpec | None = None
    reconstructed: dict[str, str] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _camera_consistent(self) -> Datasheet:
        # A robot that claims a hyperspectral camera must say how long a picture takes.
        if self.hyperspectral and self.picture_time_s <= 0:
            raise ValueError("picture_time_s must be > 0 when hyperspectral is true")
        return self

    @property
    def lifetime_s(self) -> float:
        """L in seconds (the cost model's time unit)."""
        return self.lifetime_days * SECONDS_PER_DAY

    @property
    def f_t(self) -> float:
        """F_T default: the datasheet's C_T."""
        return self.c_t

    @property
    def can_image(self) -> bool:
        return self.hyperspectral and self.picture_time_s > 0

    @property
    def can_process(self) -> bool:
        return self.processing_time_s > 0 or self.processing_power_w > 0


def _data_text() -> str:
    return resources.files("mob.engine").joinpath("data/datasheets.json").read_text("utf-8")


def parse_datasheets(text: str, origin: str = "<text>") -> dict[str, Datasheet]:
    """Parse a JSON list of datasheets; names must be unique."""
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasheetError(f"{origin}: not JSON: {exc}") from exc
    if not isinstance(raw, list):
        raise DatasheetError(f"{origin}: expected a JSON list of datasheets")
    out: dict[str, Datasheet] = {}
    for i, item in enumerate(raw):
        try:
            ds = Datasheet.model_validate(item)
        except ValidationError as exc:
            first = exc.errors()[0]
            loc = ".".join(str(p) for p in first["loc"]) or "input"
            raise DatasheetError(f"{origin}[{i}].{loc}: {first['msg']}") from exc
        if ds.name in out:
            raise DatasheetError(f"{origin}[{i}].name: duplicate datasheet {ds.name!r}")
        out[ds.name] = ds
    return out


@lru_cache(maxsize=1)
def _shipped() -> dict[str, Datasheet]:
    return parse_datasheets(_data_text(), "engine/data/datasheets.json")


def load_datasheets(path: str | Path | None = None) -> dict[str, Datasheet]:
    """All datasheets by name: the shipped ones, or those of a JSON file at `path`."""
    if path is None:
        return dict(_shipped())
    p = Path(path)
    try:
        text = p.read_text("utf-8")
    except OSError as exc:
        raise DatasheetError(f"datasheet file {p}: {exc.strerror}") from exc
    return parse_datasheets(text, str(p))


def get_datasheet(name: str) -> Datasheet:
    """One shipped datasheet by name (e.g. 'a200_0001', 'husky_ro', 'jackal_r1')."""
    sheets = _shipped()
    try:
        return sheets[name]
    except KeyError:
        raise UnknownDatasheetError(
            f"unknown datasheet {name!r}; known: {', '.join(sorted(sheets))}"
        ) from None


def table_4_7() -> list[Datasheet]:
    """The nine market robots of thesis Table 4.7, in table order."""
    return [d for d in _shipped().values() if d.source == "thesis Table 4.7"]


def table_6_4() -> list[Datasheet]:
    """The four robots of thesis Table 6.4 (R_o Husky, R_1..R_3 Jackal)."""
    return [d for d in _shipped().values() if d.source == "thesis Table 6.4"]
