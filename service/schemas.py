"""Request and response models of the v1 API (docs/api.md).  SI units; each field's unit is in its name.

Every model rejects NaN and infinities (``allow_inf_nan=False``): JSON has no
NaN, and Python's parser would otherwise let ``NaN``, ``Infinity`` and
``1e400`` through as floats.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, model_validator
from pydantic.config import JsonDict
from pydantic.json_schema import SkipJsonSchema

from core.geo import ResamplingMethod
from core.planner import (
    AIRSPEED_RANGE_MPS,
    MAX_AIRSPEED_CHOICES,
    MAX_BATTERY_WH,
    MAX_ENERGY_PER_M_J,
    MAX_MASS_KG,
    MAX_POWER_W,
    MAX_VERTICAL_MPS,
)
from core.wind import wind_vector_from
from core.windfield import (
    ALPHA_RANGE,
    DEFAULT_ALPHA,
    DEFAULT_REF_HEIGHT_M,
    DEFAULT_Z0_M,
    MAX_Z0_M,
    REF_HEIGHT_RANGE_M,
)

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
#: The fastest wind a sample may give, m/s per component: a physical bound, so that ground speeds and
#: times computed from it stay finite (a 1e306 m/s wind made them overflow), and above the fastest
#: wind a telemetry estimate can give (MAX_TELEMETRY_MPS below), whose series is a plan's wind.
MAX_WIND_MPS = 300.0
WindVec3 = Annotated[
    list[Annotated[Finite, Field(ge=-MAX_WIND_MPS, le=MAX_WIND_MPS)]], Field(min_length=3, max_length=3)
]
Index3 = Annotated[list[Annotated[int, Field(ge=0, le=2**31 - 1)]], Field(min_length=3, max_length=3)]

#: The id of core.scenarios.hilly_heights() with the default parameters (the paper-like terrain), so that
#: the examples run as they stand once that terrain is uploaded (a test keeps it in step).
PAPER_TERRAIN_ID = "t_ac7ed1e6e0652b71de4f6de3"

PAPER_FIXED: JsonDict = {
    "terrain_id": "t_ac7ed1e6e0652b71de4f6de3",
    "start": {"index": [0, 5, 6]},
    "goal": {"index": [20, 17, 17]},
    "wind": {"interpolation": "step", "samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}]},
    "objective": "weighted",
    "weights": {"lambda1": 0.6, "lambda2": 0.4},
    "compare_classic": True,
}
PAPER_VARIABLE: JsonDict = {
    "terrain_id": "t_ac7ed1e6e0652b71de4f6de3",
    "start": {"index": [4, 4, 7]},
    "goal": {"index": [19, 19, 14]},
    "wind": {
        "interpolation": "step",
        "samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}, {"t_s": 20, "vector_mps": [-1, 1, 0]}],
    },
    "objective": "weighted",
    "weights": {"lambda1": 0.4, "lambda2": 0.6},
    "compare_classic": True,
}


#: The ceiling above ground of a DEM's voxels when the caller gives none, metres: the common legal
#: limit for UAVs (EU Regulation 2019/947 open category; FAA Part 107: 400 ft).
DEM_MAX_AGL_M = 120.0


class _Model(BaseModel):
    # strict: JSON's true is not the number 1 and "yes" is not true; an int is still a float.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


# ---------------------------------------------------------------------------------------------- terrains


Position2 = Annotated[list[Finite], Field(min_length=2, max_length=3)]
Ring = Annotated[list[Position2], Field(min_length=4, max_length=100_000)]

NOFLY_EXAMPLE: JsonDict = {
    "geometry": {
        "type": "Polygon",
        "coordinates": [[[60.0, 40.0], [140.0, 40.0], [140.0, 160.0], [60.0, 160.0], [60.0, 40.0]]],
    },
    "crs": "local",
    "floor_m": 0,
    "ceiling_m": 150,
    "ref": "amsl",
}


class PolygonIn(_Model):
    """A GeoJSON (RFC 7946) Polygon."""

    type: Literal["Polygon"]
    coordinates: list[Ring] = Field(
        min_length=1,
        description="A list of linear rings (the first is the outside), each a closed list of at least "
        "4 `[x, y]` positions.",
    )


class MultiPolygonIn(_Model):
    """A GeoJSON (RFC 7946) MultiPolygon."""

    type: Literal["MultiPolygon"]
    coordinates: list[Annotated[list[Ring], Field(min_length=1)]] = Field(
        min_length=1, description="A list of Polygons' coordinates: each a list of linear rings."
    )


#: A no-fly volume's outline: its ``type`` says how deep its coordinates are nested, so a bad one is
#: told what is wrong in its own form.
PolygonGeometry = Annotated[PolygonIn | MultiPolygonIn, Field(discriminator="type")]


class NoFlyVolume(_Model):
    """Airspace the UAV must stay out of: a polygon between a floor and a ceiling.

    Every voxel whose cell the polygon touches and whose height band meets
    `[floor_m, ceiling_m]` is blocked, so a plan never crosses the volume.
    """

    model_config = ConfigDict(
        strict=True, extra="forbid", allow_inf_nan=False, json_schema_extra={"examples": [NOFLY_EXAMPLE]}
    )

    geometry: PolygonGeometry
    crs: Literal["lonlat", "terrain", "local"] = Field(
        "lonlat",
        description="What the coordinates are: `lonlat` (WGS 84 degrees, [lon, lat]; needs a georeferenced "
        "terrain), `terrain` (the terrain's own CRS, e.g. UTM metres) or `local` (metres from the centre "
        "of the terrain's first cell, as `position_m`; works on any terrain).",
    )
    floor_m: Finite = Field(0.0, ge=-100_000, le=100_000, description="Bottom of the volume, metres.")
    ceiling_m: Finite | None = Field(
        None, ge=-100_000, le=100_000, description="Top of the volume, metres; null for no top."
    )
    ref: Literal["agl", "amsl"] = Field(
        "agl", description="Floor and ceiling above ground level (`agl`) or above the datum (`amsl`)."
    )


NoFlyList = Annotated[list[NoFlyVolume], Field(max_length=100)]


class TerrainCreate(_Model):
    """A height field to voxelise (paper Eq. 1).  Lengths in metres."""

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        allow_inf_nan=False,
        json_schema_extra={
            "examples": [
                {
                    "heights_m": [[12.0, 14.5, 13.0], [13.1, 15.2, 14.0], [12.5, 13.9, None]],
                    "cell_m": 10,
                    "dz_m": 10,
                    "z_max_m": 200,
                    "clearance_m": 10,
                    "side_rule": "paper",
                    "max_agl_m": None,
                }
            ]
        },
    )

    heights_m: list[Annotated[list[Finite | None], Field(min_length=1)]] = Field(
        min_length=1,
        description="Heights in metres above the datum, `heights_m[j][i]`: row j = 0 is the "
        "southern edge, i runs east. `null` marks nodata (blocked at every level).",
    )
    cell_m: Finite = Field(
        10.0, ge=0.01, le=100_000, description="Horizontal cell size, metres (the paper: 10)."
    )
    dz_m: Finite = Field(10.0, ge=0.01, le=10_000, description="Vertical voxel size, metres (the paper: 10).")
    z_max_m: Finite = Field(
        200.0, gt=0, le=100_000, description="Ceiling, metres; levels 0..floor(z_max_m/dz_m)."
    )
    clearance_m: Finite = Field(10.0, ge=0, le=100_000, description="Clearance above the terrain, metres.")
    side_rule: Literal["paper", "max8"] = Field(
        "paper",
        description="`paper` (Eq. 1's neighbour means) or `max8` (maximum of the eight neighbours, safer).",
    )
    max_agl_m: Finite | None = Field(
        None, gt=0, le=100_000, description="Optional ceiling above ground level, metres."
    )
    nofly: NoFlyList | None = Field(
        None,
        description="No-fly volumes whose voxels are blocked; the terrain id covers them. On a height "
        "field without georeference give their coordinates with `crs: local` (metres).",
        examples=[[NOFLY_EXAMPLE]],
    )


class TerrainUploadForm(_Model):
    """The form fields of a multipart DEM upload (the raster itself is the field `file`)."""

    # Form fields are strings: "30" must become 30.0 here, so this model alone is lax.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=False)

    cell_m: Finite | None = Field(
        None,
        ge=0.01,
        le=100_000,
        description="Resample to square cells of this size, metres; default native.",
    )
    # The core's list of methods, so that the two never drift apart.
    resampling: ResamplingMethod = Field(
        "bilinear", description="Resampling method used when the grid is resampled or reprojected."
    )
    crs: str | None = Field(
        None,
        min_length=1,
        max_length=20_000,
        description="CRS of a file that has none (EPSG code, WKT or PROJ string), e.g. `EPSG:4326`.",
    )
    dz_m: Finite = Field(10.0, ge=0.01, le=10_000, description="Vertical voxel size, metres.")
    z_max_m: Finite | None = Field(
        None,
        gt=0,
        le=100_000,
        description="Ceiling above the datum, metres; levels 0..floor(z_max_m/dz_m). Default: the highest "
        "ground plus `max_agl_m`, so that the grid reaches every voxel the aircraft may use.",
    )
    clearance_m: Finite = Field(10.0, ge=0, le=100_000, description="Clearance above the terrain, metres.")
    side_rule: Literal["paper", "max8"] = Field("paper", description="As for a JSON height field.")
    max_agl_m: Finite = Field(
        DEM_MAX_AGL_M,
        gt=0,
        le=100_000,
        description="Ceiling above ground level, metres (default 120 m, a common legal ceiling for UAVs).",
    )
    nofly: NoFlyList | None = Field(
        None, description="No-fly volumes, as a JSON array (a string form field) of NoFlyVolume objects."
    )


class Shape(_Model):
    """Voxel grid size."""

    nx: int = Field(description="Voxels along x (east).")
    ny: int = Field(description="Voxels along y (north).")
    nz: int = Field(description="Levels (up).")


class TerrainOut(_Model):
    """A voxelised terrain's metadata."""

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "terrain_id": "t_ac7ed1e6e0652b71de4f6de3",
                    "shape": {"nx": 21, "ny": 21, "nz": 21},
                    "cell_m": 10.0,
                    "dz_m": 10.0,
                    "z_max_m": 200.0,
                    "clearance_m": 10.0,
                    "side_rule": "paper",
                    "max_agl_m": None,
                    "free_voxels": 5123,
                    "nodata_columns": 0,
                    "height_range_m": [0.0, 196.5],
                    "created": True,
                }
            ]
        },
    )

    terrain_id: str = Field(
        description="Content-derived id: the same heights and parameters give the same id."
    )
    shape: Shape
    cell_m: float = Field(description="Horizontal cell size, metres.")
    dz_m: float = Field(description="Vertical voxel size, metres.")
    z_max_m: float = Field(description="Ceiling, metres.")
    clearance_m: float = Field(description="Clearance above the terrain, metres.")
    side_rule: Literal["paper", "max8"]
    max_agl_m: float | None = Field(description="Ceiling above ground level, metres, or null.")
    free_voxels: int = Field(description="Voxels the UAV may occupy.")
    nodata_columns: int = Field(description="Columns with no height (blocked at every level).")
    height_range_m: Annotated[list[float], Field(min_length=2, max_length=2)] = Field(
        description="Lowest and highest valid height, metres."
    )
    created: bool = Field(description="True when this request voxelised it; false when it was already known.")
    georeferenced: bool = Field(
        False, description="Whether longitude/latitude work on this terrain (a DEM with an Earth CRS)."
    )
    crs: str | None = Field(None, description="The terrain's CRS as WKT (null for a plain height field).")
    epsg: int | None = Field(None, description="The CRS's EPSG code, when it has one.")
    datum: str | None = Field(None, description="The CRS's datum name.")
    origin: list[float] | None = Field(
        None, description="The first (south-west) cell's centre [x, y] in the CRS: `position_m` [0, 0]."
    )
    bounds: list[float] | None = Field(None, description="[west, south, east, north] cell edges in the CRS.")
    bounds_lonlat: list[float] | None = Field(
        None, description="[west, south, east, north] in degrees (WGS 84), when georeferenced."
    )
    resampling: str | None = Field(None, description="The resampling method used, or null when none was.")
    source_shape: dict[str, int] | None = Field(None, description="The raster's {ny, nx} as uploaded.")
    notes: list[str] = Field(default_factory=list, description="What was assumed or changed on import.")
    nofly_volumes: int = Field(0, description="How many no-fly volumes were applied.")


class TerrainHeightsOut(_Model):
    """A terrain's height field, as voxelised."""

    terrain_id: str
    cell_m: float = Field(description="Horizontal cell size, metres.")
    heights_m: list[list[float | None]] = Field(
        description="Heights in metres above the datum, `heights_m[j][i]`, row 0 south; null for nodata."
    )


# ------------------------------------------------------------------------------------------------- wind


class WindSample(_Model):
    """The wind from ``t_s`` on: ``vector_mps``, or ``speed_mps`` and ``from_deg`` as forecasts give it."""

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        allow_inf_nan=False,
        json_schema_extra={
            "examples": [{"t_s": 0, "vector_mps": [5, 0, 0]}, {"t_s": 0, "speed_mps": 5, "from_deg": 270}]
        },
    )

    t_s: Finite = Field(ge=0, description="Seconds since departure.")
    vector_mps: WindVec3 | None = Field(
        None,
        description="Wind [east, north, up] in m/s, each within ±300, the direction the air moves TO: "
        "[5, 0, 0] blows from the west toward the east.",
    )
    speed_mps: Finite | None = Field(None, ge=0, le=200, description="Horizontal wind speed, m/s.")
    from_deg: Finite | None = Field(
        None,
        ge=0,
        le=360,
        description="Direction the wind comes FROM, degrees clockwise from north (meteorological): "
        "270 = from the west = `vector_mps` [speed, 0, 0].",
    )

    @model_validator(mode="after")
    def _one_form(self) -> WindSample:
        forecast = (self.speed_mps is not None, self.from_deg is not None)
        if self.vector_mps is not None:
            if any(forecast):
                raise ValueError("give either vector_mps, or speed_mps and from_deg, not both")
        elif self.speed_mps is None or self.from_deg is None:
            raise ValueError("a wind sample needs vector_mps, or both speed_mps and from_deg")
        else:  # normalised to the vector: what the planner and any re-validation (batch defaults) read
            self.vector_mps = list(wind_vector_from(self.speed_mps, self.from_deg))
            self.speed_mps = self.from_deg = None
        return self


class WindShearIn(_Model):
    """How the wind grows with height above the ground (model.md "Wind"): the samples are the wind at
    ``reference_height_m`` above the ground, and a voxel ``h`` metres above the ground of its column feels
    them times ``(h / reference_height_m) ** alpha`` (``power``) or ``ln(h / z0_m) / ln(reference_height_m /
    z0_m)`` (``log``), ``h`` held at 1 m or more."""

    model_config = ConfigDict(
        extra="forbid",
        allow_inf_nan=False,
        strict=True,
        json_schema_extra={
            "examples": [
                {"law": "power", "alpha": 0.14},
                {"law": "log", "z0_m": 0.03, "reference_height_m": 10},
            ]
        },
    )

    law: Literal["power", "log"] = Field(
        description="`power` (exponent `alpha`) or `log` (roughness length `z0_m`)."
    )
    alpha: Finite = Field(
        DEFAULT_ALPHA,
        ge=ALPHA_RANGE[0],
        le=ALPHA_RANGE[1],
        description="The power law's exponent (default 1/7, open farmland); `power` only.",
    )
    z0_m: Finite = Field(
        DEFAULT_Z0_M,
        gt=0,
        le=MAX_Z0_M,
        description="The roughness length, m (default 0.03, open farmland); `log` only.",
    )
    reference_height_m: Finite = Field(
        DEFAULT_REF_HEIGHT_M,
        ge=REF_HEIGHT_RANGE_M[0],
        le=REF_HEIGHT_RANGE_M[1],
        description="Height above the ground the samples hold at, m (default 10, the WMO's).",
    )

    @model_validator(mode="after")
    def _one_law(self) -> WindShearIn:
        other = "z0_m" if self.law == "power" else "alpha"
        if other in self.model_fields_set:
            raise ValueError(f"{other} does not apply to the {self.law} law")
        return self


Grid4 = list[list[list[list[Finite]]]]
#: An ISO 8601 time: a string in a JSON body, parsed whether the body comes as JSON or as Python.
IsoTime = Annotated[datetime, Field(strict=False)]


class WindFieldIn(_Model):
    """A gridded wind field (model.md "Wind"): `u`, `v` (and `w`) as `[time][level][y][x]` in m/s
    (east, north, up), at heights `levels_m` above the ground, at the grid points `x` by `y` in `crs`,
    over `times` (ISO 8601, UTC) or `times_s` (seconds since departure)."""

    model_config = ConfigDict(
        extra="forbid",
        allow_inf_nan=False,
        strict=True,
        json_schema_extra={
            "examples": [
                {
                    "crs": "terrain",
                    "x": [0, 1000],
                    "y": [0, 1000],
                    "levels_m": [10, 100],
                    "times_s": [0],
                    "u": [[[[3, 3], [3, 3]], [[5, 5], [5, 5]]]],
                    "v": [[[[0, 0], [0, 0]], [[1, 1], [1, 1]]]],
                }
            ]
        },
    )

    crs: str = Field(
        "terrain",
        min_length=1,
        max_length=2000,
        description="`terrain`: metres east and north of the terrain's first cell centre (any terrain); "
        "else a CRS (`EPSG:4326`: x longitude, y latitude) for georeferenced terrains.",
    )
    x: list[Finite] = Field(min_length=1, description="Grid x coordinates, strictly increasing.")
    y: list[Finite] = Field(min_length=1, description="Grid y coordinates, strictly increasing.")
    levels_m: list[Finite] = Field(
        min_length=1, description="Heights above the ground, m, strictly increasing."
    )
    times: list[IsoTime] | None = Field(
        None, description="Absolute times (ISO 8601, UTC); a plan then gives `depart_at`."
    )
    times_s: list[Finite] | None = Field(None, description="Or: seconds since departure, from 0.")
    u: Grid4 = Field(description="Eastward wind, m/s, `[time][level][y][x]`.")
    v: Grid4 = Field(description="Northward wind, m/s, `[time][level][y][x]`.")
    w: Grid4 | None = Field(None, description="Upward wind, m/s (none: 0).")

    @model_validator(mode="after")
    def _one_clock(self) -> WindFieldIn:
        if (self.times is None) == (self.times_s is None):
            raise ValueError("give either times (absolute) or times_s (seconds since departure)")
        return self


class WindFieldOut(_Model):
    """A stored wind field: its id (from its content) and what it holds."""

    wind_id: str = Field(description="Content id: give it as a plan's `wind.wind_id`.")
    created: bool = Field(description="False when the same field was known already.")
    crs: str
    shape: list[int] = Field(description="[times, levels, y, x].")
    times: list[str] | None = Field(
        None, description="Absolute times (ISO 8601, UTC), if the field has them."
    )
    times_s: list[float] | None = Field(None, description="Seconds since departure, if the field has them.")
    levels_m: list[float]
    x_range: list[float] = Field(description="[least, largest] x coordinate.")
    y_range: list[float] = Field(description="[least, largest] y coordinate.")
    max_speed_mps: float = Field(description="The field's largest wind speed, m/s.")


class WindIn(_Model):
    """A wind time series, ground frame, or a stored gridded field by `wind_id`.  Before the first
    sample the first holds, after the last the last."""

    interpolation: Literal["step", "linear"] = Field(
        "step", description="`step` holds each sample until the next (the paper); `linear` interpolates."
    )
    samples: list[WindSample] = Field(
        default_factory=list, description="Samples in strictly increasing time (not with `wind_id`)."
    )
    shear: WindShearIn | None = Field(
        None,
        description="How the wind grows with height above the ground; none: the samples hold at all heights.",
    )
    wind_id: str | None = Field(
        None,
        min_length=1,
        max_length=100,
        description="A gridded field from POST /v1/winds: each voxel feels the field's wind at its centre.",
    )
    depart_at: IsoTime | None = Field(
        None,
        description="Departure time (ISO 8601, UTC) for a field with absolute times: picks its window.",
    )
    #: The stored field of ``wind_id``, set by the service before the plan runs (never by a client).
    field: SkipJsonSchema[WindFieldIn | None] = Field(None, exclude=False)

    @model_validator(mode="after")
    def _one_source(self) -> WindIn:
        if self.wind_id is None:
            if not self.samples:
                raise ValueError("a wind needs samples, or a wind_id")
            if self.depart_at is not None:
                raise ValueError("depart_at applies to a wind_id's field only")
        else:
            if self.samples:
                raise ValueError("give either samples or a wind_id, not both")
            if self.shear is not None:
                raise ValueError("a gridded field has its own levels: shear applies to samples only")
        return self


# ------------------------------------------------------------------------------------------------ plans


class IndexPoint(_Model):
    """A voxel by grid index."""

    index: Index3 = Field(description="0-based voxel index [i, j, k] = [x, y, z].")


class PositionPoint(_Model):
    """A position; it snaps to the nearest voxel centre."""

    position_m: Vec3 = Field(description="[x, y, z] in metres from the centre of cell (0, 0), z above datum.")


class LonLatPoint(_Model):
    """A geographic point on a georeferenced terrain; it snaps to the nearest voxel centre."""

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        allow_inf_nan=False,
        json_schema_extra={"examples": [{"lonlat": [8.541, 47.372], "alt_m": 30, "alt_ref": "agl"}]},
    )

    lonlat: Annotated[list[Finite], Field(min_length=2, max_length=2)] = Field(
        description="[longitude, latitude] in degrees, WGS 84 (RFC 7946 order)."
    )
    alt_m: Finite = Field(ge=-100_000, le=100_000, description="Altitude, metres.")
    alt_ref: Literal["agl", "amsl"] = Field(
        "agl", description="`agl`: above the ground of the point's column; `amsl`: above the datum."
    )


class CrsPoint(_Model):
    """A point in the terrain's own CRS (e.g. UTM easting/northing); it snaps to the nearest voxel centre."""

    crs_xy: Annotated[list[Finite], Field(min_length=2, max_length=2)] = Field(
        description="[x, y] in the terrain's CRS units (metres)."
    )
    alt_m: Finite = Field(ge=-100_000, le=100_000, description="Altitude, metres.")
    alt_ref: Literal["agl", "amsl"] = Field(
        "agl", description="`agl`: above the ground of the point's column; `amsl`: above the datum."
    )


PointIn = IndexPoint | PositionPoint | LonLatPoint | CrsPoint


class Weights(_Model):
    """The weighted objective's λ1 (distance energy) and λ2 (wind cost); λ1 + λ2 = 1."""

    lambda1: Finite = Field(1.0, ge=0, le=1, description="Weight of Eq. 7's distance energy.")
    lambda2: Finite = Field(0.0, ge=0, le=1, description="Weight of Eq. 8's wind cost.")


class RotaryWingIn(_Model):
    """The rotary-wing power model's parameters (Zeng, Xu and Zhang 2019; model.md "Energy and battery")."""

    blade_profile_w: Finite = Field(
        ge=0, le=MAX_POWER_W, description="P0, the blade profile power in hover, W."
    )
    induced_w: Finite = Field(ge=0, le=MAX_POWER_W, description="Pi, the induced power in hover, W.")
    # Eq. (P(V)) divides by U_tip^2 and v0^2: lower bounds far below any rotor's keep the squares
    # from underflowing to zero (v0 = 5e-324 divided by zero).
    tip_speed_mps: Finite = Field(ge=1, le=1000, description="U_tip, the rotor blade's tip speed, m/s.")
    induced_velocity_mps: Finite = Field(
        ge=0.01, le=1000, description="v0, the mean rotor induced velocity in hover, m/s."
    )
    fuselage_drag_ratio: Finite = Field(gt=0, le=1000, description="d0, the fuselage drag ratio.")
    rotor_solidity: Finite = Field(gt=0, le=1, description="s, the rotor solidity.")
    air_density_kg_m3: Finite = Field(1.225, gt=0, le=10, description="rho, the air density, kg/m^3.")
    rotor_area_m2: Finite = Field(gt=0, le=1000, description="A, the rotors' disc area together, m^2.")


class AirspeedRangeIn(_Model):
    """Airspeeds from `min_mps` to `max_mps` every `step_mps` (both ends included when the step fits)."""

    min_mps: Finite = Field(ge=AIRSPEED_RANGE_MPS[0], le=AIRSPEED_RANGE_MPS[1])
    max_mps: Finite = Field(ge=AIRSPEED_RANGE_MPS[0], le=AIRSPEED_RANGE_MPS[1])
    step_mps: Finite = Field(1.0, gt=0, le=AIRSPEED_RANGE_MPS[1])

    @model_validator(mode="after")
    def _ordered(self) -> AirspeedRangeIn:
        if self.max_mps < self.min_mps:
            raise ValueError("max_mps must be >= min_mps")
        if (self.max_mps - self.min_mps) / self.step_mps + 1 > MAX_AIRSPEED_CHOICES + 1e-9:
            raise ValueError(f"a range of at most {MAX_AIRSPEED_CHOICES} airspeeds")
        return self


Airspeed = Annotated[Finite, Field(ge=AIRSPEED_RANGE_MPS[0], le=AIRSPEED_RANGE_MPS[1])]


def _airspeed_form(value: Any) -> str:
    """Which form of ``aircraft.airspeed_mps`` ``value`` has: ``range`` (an object), ``list`` or
    ``number``.  A bad value is then told what is wrong with it in its own form, not in all three."""
    if isinstance(value, dict | AirspeedRangeIn):
        return "range"
    return "list" if isinstance(value, list | tuple) else "number"


#: ``aircraft.airspeed_mps``: one airspeed, a list of them, or a range.
AirspeedChoice = Annotated[
    Annotated[Airspeed, Tag("number")]
    | Annotated[list[Airspeed], Field(min_length=1, max_length=MAX_AIRSPEED_CHOICES), Tag("list")]
    | Annotated[AirspeedRangeIn, Tag("range")],
    Discriminator(_airspeed_form),
]


class AircraftIn(_Model):
    """The UAV: a named `profile` fills every field not given (docs/model.md "Energy and battery")."""

    profile: Literal["zeng2019_quad", "spraying_hex_40kg"] | None = Field(
        None,
        description="A named aircraft (mass, power curve, cruise airspeed, climb and descent limits); "
        "fields given here override it.",
    )
    airspeed_mps: AirspeedChoice | None = Field(
        None,
        description="Airspeed, m/s (default: the profile's cruise, else 6); a list or a range plans at "
        "each and returns the best by `airspeed_select`, with the table of the others.",
    )
    airspeed_select: Literal["energy", "time"] = Field(
        "energy",
        description="Of several airspeeds keep the least `energy_wh` (time without energy model), or time.",
    )
    r1_j_per_m: Finite = Field(
        106.0, ge=0, le=MAX_ENERGY_PER_M_J, description="Energy per metre of horizontal motion, J/m (Eq. 7)."
    )
    r2_j_per_m: Finite = Field(
        340.0, ge=0, le=MAX_ENERGY_PER_M_J, description="Energy per metre of vertical motion, J/m (Eq. 7)."
    )
    power_w: Finite | None = Field(
        None, ge=0, le=MAX_POWER_W, description="Power, W; gives `energy_j` = power x time (Eq. 16)."
    )
    mass_kg: Finite | None = Field(None, gt=0, le=MAX_MASS_KG, description="Take-off mass with payload, kg.")
    rotor: RotaryWingIn | None = Field(None, description="The rotary-wing power model's parameters.")
    power_curve: (
        Annotated[
            list[Annotated[list[Finite], Field(min_length=2, max_length=2)]],
            Field(min_length=2, max_length=200),
        ]
        | None
    ) = Field(
        None,
        description="A measured level-flight power curve: [airspeed_mps, power_w] rows, airspeeds rising.",
    )
    max_climb_mps: Finite | None = Field(
        None, gt=0, le=MAX_VERTICAL_MPS, description="Fastest climb, m/s (default: the profile's, else none)."
    )
    max_descent_mps: Finite | None = Field(
        None,
        gt=0,
        le=MAX_VERTICAL_MPS,
        description="Fastest descent, m/s (default: the profile's, else none).",
    )
    battery_wh: Finite | None = Field(
        None, ge=0, le=MAX_BATTERY_WH, description="Energy left in the battery at departure, Wh."
    )
    reserve_pct: Finite = Field(
        20.0, ge=0, lt=100, description="Share of `battery_wh` to keep on arrival, %."
    )

    @model_validator(mode="after")
    def _one_power_curve(self) -> AircraftIn:
        if self.rotor is not None and self.power_curve is not None:
            raise ValueError("give the rotary-wing model (rotor) or a measured power_curve, not both")
        return self


class SearchFields(_Model):
    """The fields of a plan that shape the search: wind, objective, weights, aircraft and budget."""

    wind: WindIn | None = Field(None, description="Wind over time; none means calm.")
    objective: Literal["weighted", "time", "distance", "energy"] = Field(
        "time",
        description="`time` (the exact least flight time under the wind; at constant power the "
        "least energy too, paper Eq. 16), `energy` (the exact least energy in J: the power curve at "
        "the airspeed flown x time, plus m g x climb; needs `aircraft.mass_kg` and a power curve), "
        "`weighted` (the paper's G + H with λ) or `distance` (shortest track).",
    )
    weights: Weights = Field(default_factory=Weights)
    heuristic: Literal["paper", "admissible"] = Field(
        "paper",
        description="Eq. 9 as published, or scaled by λ1 (admissible; then the lattice bound where larger).",
    )
    wind_cost: Literal["paper", "energy_scaled"] = Field(
        "paper", description="Eq. 8's wind term as published, or scaled by r1 x step length."
    )
    neighborhood: Literal["forward17", "full26"] = Field(
        "forward17", description="The paper's 17 moves or all 26."
    )
    flight_model: Literal["wind_triangle", "paper"] = Field(
        "wind_triangle", description="Ground speed model."
    )
    aircraft: AircraftIn = Field(default_factory=AircraftIn)
    deadline_s: Finite | None = Field(
        None, gt=0, description="Search time budget, seconds (capped by the server)."
    )
    max_expansions: int | None = Field(
        None, ge=1, le=2**53, description="Expansion budget (capped by the server)."
    )


class PlanFields(SearchFields):
    """Every field of a plan request but the terrain and the two points: a batch's `defaults`."""

    compare_classic: bool = Field(False, description="Also plan with the classic A* and report savings.")
    path: Literal["legs", "waypoints", "voxels"] = Field(
        "legs",
        description="Straight legs between free points (the lattice path shortened), the lattice path's "
        "turning points, or every voxel.",
    )


class _Transit(_Model):
    terrain_id: str | None = Field(
        None,
        min_length=1,
        max_length=100,
        description="Id from `POST /v1/terrains`; leave it out to plan on the service's region "
        "(`GET /v1/region`), with points in lon/lat or the region's CRS.",
    )
    start: PointIn = Field(
        description="Start voxel: by index, position, lon/lat (georeferenced terrain) or CRS coordinates."
    )
    goal: PointIn = Field(
        description="Goal voxel: by index, position, lon/lat (georeferenced terrain) or CRS coordinates."
    )


class PlanRequest(PlanFields, _Transit):  # this base order puts terrain_id, start and goal first
    """A transit to plan.  Only `start` and `goal` are required (and `terrain_id`, unless the service
    has a region); the objective defaults to `time`, the other defaults are the paper's."""

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        allow_inf_nan=False,
        json_schema_extra={"examples": [PAPER_FIXED, PAPER_VARIABLE]},
    )


class PointOut(_Model):
    """A start or goal as planned."""

    index: list[int] = Field(description="Voxel index [i, j, k].")
    position_m: list[float] = Field(description="Voxel centre [x, y, z], metres.")
    requested_position_m: list[float] | None = Field(
        None, description="The position asked for, before snapping."
    )
    lonlat: list[float] | None = Field(
        None, description="[lon, lat] of the voxel centre, degrees (georeferenced terrains only)."
    )
    alt_amsl_m: float | None = Field(None, description="Voxel centre's altitude above the datum, metres.")
    alt_agl_m: float | None = Field(
        None, description="Voxel centre's altitude above the ground of its column, metres."
    )


class MetricsOut(_Model):
    """model.md's path metrics, computed from the returned path."""

    length_m: float = Field(description="Track length, metres (Eqs. 12, 14).")
    flight_time_s: float = Field(description="Flight time, seconds (Eqs. 13, 15).")
    distance_energy_j: float = Field(description="Eq. 7's distance energy, joules.")
    wind_cost: float = Field(description="Sum of Eq. 8's |cos Ω - 1| over the steps (dimensionless).")
    energy_j: float | None = Field(description="power_w x flight_time_s, joules; null without power_w.")
    climb_m: float = Field(description="Total ascent, metres.")
    descent_m: float = Field(description="Total descent, metres.")
    energy_wh: float | None = Field(
        None, description="P(airspeed) x time + m g x climb, Wh; null without a mass and power curve."
    )


class WaypointOut(_Model):
    """A point of the path."""

    index: list[int] = Field(description="Voxel index [i, j, k].")
    position_m: list[float] = Field(description="Voxel centre [x, y, z], metres.")
    t_s: float = Field(description="Predicted arrival time, seconds since departure.")
    ground_speed_mps: float | None = Field(
        description="Ground speed on the leg leaving this point, m/s (null at the goal)."
    )
    wind_mps: list[float] = Field(
        description="Wind [wx, wy, wz], m/s, at the start of the leg leaving this point (its arrival time)."
    )
    lonlat: list[float] | None = Field(
        None, description="[lon, lat] of the voxel centre, degrees (georeferenced terrains only)."
    )
    alt_amsl_m: float | None = Field(None, description="Voxel centre's altitude above the datum, metres.")
    alt_agl_m: float | None = Field(
        None, description="Voxel centre's altitude above the ground of its column, metres."
    )
    energy_wh: float | None = Field(
        None, description="Energy used on arrival, Wh (null without an energy model)."
    )


class LegOut(_Model):
    """A straight leg, from waypoint n to waypoint n + 1."""

    length_m: float
    flight_time_s: float = Field(description="Its time under the wind, across wind changes, seconds.")
    energy_wh: float | None = Field(description="Its energy, Wh (null without an energy model).")


class LatticeOut(_Model):
    """The lattice path the legs shorten."""

    waypoints: int = Field(description="Its turning points, start and goal included.")
    metrics: MetricsOut


class BatteryOut(_Model):
    """Whether the transit fits the battery."""

    battery_wh: float
    reserve_pct: float
    usable_wh: float = Field(description="battery_wh less the reserve, Wh.")
    feasible: bool = Field(description="The transit's energy_wh is at most usable_wh.")
    margin_wh: float = Field(description="usable_wh - energy_wh, Wh (negative: it does not fit).")
    margin_hover_min: float | None = Field(description="The margin in minutes of hover at P(0).")


class AirspeedRowOut(_Model):
    """One airspeed of a choice."""

    airspeed_mps: float
    flight_time_s: float | None
    energy_wh: float | None
    chosen: bool
    saving_pct: float | None = Field(
        description="100 x (this - chosen) / this, of energy_wh (or time): what the chosen airspeed saves."
    )
    problem: str | None = Field(description="The problem code where no plan was found at this airspeed.")


class AircraftOut(_Model):
    """The airspeed planned and the aircraft's own."""

    airspeed_mps: float
    default_airspeed_mps: float | None = Field(
        description="The autopilot's cruise (the profile's, else 6 m/s)."
    )


class RegionTilesOut(_Model):
    """How the region is cut into tiles."""

    cells: int = Field(description="Cells per side of a tile.")
    nx: int = Field(description="Tiles along x (east).")
    ny: int = Field(description="Tiles along y (north).")


class RegionVoxelsOut(_Model):
    """The voxel settings of the region's tiles."""

    dz_m: float = Field(description="Height of a voxel, metres.")
    clearance_m: float = Field(description="Clearance above the terrain, metres.")
    side_rule: Literal["paper", "max8"]
    max_agl_m: float = Field(description="Ceiling above the ground, metres.")


class RegionShape(_Model):
    """Size of the region's planning grid, in cells."""

    nx: int = Field(description="Cells along x (east).")
    ny: int = Field(description="Cells along y (north).")


class RegionOut(_Model):
    """The region the service plans on when a request has no `terrain_id`."""

    region_id: str = Field(description="Content id of the DEM and its planning grid.")
    crs: str | None = Field(
        description="The planning CRS, as WKT (metric; a geographic DEM is in its UTM zone)."
    )
    epsg: int | None = Field(description="Its EPSG code, where it has one.")
    bounds: list[float] = Field(description="[west, south, east, north] cell edges in the CRS, metres.")
    bounds_lonlat: list[float] | None = Field(description="The same box in degrees; null for a local CRS.")
    cell_m: float = Field(description="Cell size, metres.")
    shape: RegionShape
    tiles: RegionTilesOut
    voxels: RegionVoxelsOut
    max_corridor_voxels: int = Field(description="Most band voxels a plan's corridor may hold.")


class CorridorOut(_Model):
    """The corridor of region tiles a region plan searched (docs/api.md "Regions")."""

    tiles: int = Field(description="Tiles in the final corridor.")
    widenings: int = Field(description="Times the corridor grew because the search reached its edge.")
    band_voxels: int = Field(description="Voxels of the band the aircraft may use in the corridor.")
    box_voxels: int = Field(
        description="Voxels a box from the lowest ground to the highest ceiling would hold."
    )
    tiles_voxelised: int = Field(description="Tiles this plan voxelised from the DEM (not cached yet).")
    dem_bytes_read: int = Field(description="Bytes of DEM heights this plan read.")


class SearchOut(_Model):
    """How the search went."""

    neighborhood: str
    main_axis: str | None = Field(description="forward17's main axis, e.g. `+x`.")
    expanded: int = Field(description="Nodes expanded.")
    elapsed_ms: float = Field(description="Search time in the worker, milliseconds.")
    heap_peak: int = Field(description="Largest open list.")
    corridor: CorridorOut | None = Field(None, description="Region plans only: the corridor searched.")
    legs_ms: float | None = Field(
        None, description="Time the shortening into straight legs took, milliseconds."
    )


class SavingsOut(_Model):
    """100 x (classic - improved) / classic, percent."""

    length: float | None
    energy: float | None
    time: float | None


class ClassicOut(_Model):
    """The classic A*'s path, for comparison."""

    metrics: MetricsOut
    savings_pct: SavingsOut


class PlannedWindOut(_Model):
    """The wind a plan flew, shaped like a request's `wind` (a plan request with it flies the same wind):
    its samples as vectors whatever form they were given in, with their shear, or the gridded field."""

    interpolation: Literal["step", "linear"]
    samples: list[WindSample] | None = Field(
        None,
        description="The series' samples, each as `vector_mps`: the times its wind changes (none: a field).",
    )
    shear: WindShearIn | None = Field(None, description="The samples' growth with height, as requested.")
    wind_id: str | None = Field(None, description="The gridded field planned in.")
    depart_at: str | None = Field(None, description="Its departure time, as requested (ISO 8601).")


class PlanOut(_Model):
    """A planned transit."""

    plan_id: str = Field(description="Id for `GET /v1/plans/{plan_id}`.")
    terrain_id: str | None = Field(description="The terrain planned on; null for a plan on the region.")
    region_id: str | None = Field(None, description="The region's content id, for a plan on the region.")
    objective: Literal["weighted", "time", "distance", "energy"]
    path: Literal["legs", "waypoints", "voxels"]
    start: PointOut
    goal: PointOut
    metrics: MetricsOut
    waypoints: list[WaypointOut]
    search: SearchOut
    classic: ClassicOut | None = None
    legs: list[LegOut] | None = Field(None, description="With `path: legs`: each leg's figures.")
    lattice: LatticeOut | None = Field(None, description="With `path: legs`: the lattice path shortened.")
    battery: BatteryOut | None = Field(None, description="With `battery_wh` and an energy model.")
    airspeeds: list[AirspeedRowOut] | None = Field(None, description="With several airspeeds: the table.")
    aircraft: AircraftOut | None = None
    wind: PlannedWindOut | None = Field(None, description="The wind planned in; null for calm (none given).")


# ------------------------------------------------------------------------------------------------ fleet


class BatchItem(BaseModel):
    """One transit of a batch: an `id`, `start`, `goal` and any plan field, which replaces the default's.

    Only `id` is checked with the batch; the rest is checked item by item, so that a bad item fails only
    itself (its result is then an `invalid_request` problem).
    """

    model_config = ConfigDict(
        strict=True,
        extra="allow",
        allow_inf_nan=False,
        json_schema_extra={
            "examples": [
                {"id": "plot3->plot7", "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}}
            ]
        },
    )

    id: str = Field(min_length=1, max_length=100, description="The item's id, unique within the batch.")


class BatchRequest(_Model):
    """Many transits on one terrain (docs/fleet.md)."""

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        allow_inf_nan=False,
        populate_by_name=True,
        json_schema_extra={
            "examples": [
                {
                    "terrain_id": PAPER_TERRAIN_ID,
                    "defaults": {"wind": PAPER_VARIABLE["wind"], "objective": "time"},
                    "items": [
                        {"id": "a", "start": {"index": [4, 4, 7]}, "goal": {"index": [19, 19, 14]}},
                        {
                            "id": "b",
                            "start": {"index": [0, 5, 6]},
                            "goal": {"index": [20, 17, 17]},
                            "objective": "distance",
                        },
                    ],
                    "detail": "summary",
                }
            ]
        },
    )

    terrain_id: str | None = Field(
        None,
        min_length=1,
        max_length=100,
        description="Id from `POST /v1/terrains`; leave it out to plan on the service's region.",
    )
    defaults: PlanFields = Field(
        default_factory=PlanFields, description="Plan fields for every item (an item's own field wins)."
    )
    items: list[BatchItem] = Field(min_length=1, description="The transits; results come back in this order.")
    detail: Literal["full", "summary"] = Field(
        "full", description="`full`: each plan as `POST /v1/plans` returns it; `summary`: id and metrics."
    )
    run_async: bool = Field(
        False, alias="async", description="Answer 202 with a job at once instead of waiting for the results."
    )


class BatchOut(_Model):
    """A batch's results, in the items' order: a plan (`ok: true`) or a problem object (`ok: false`)."""

    terrain_id: str | None
    count: int
    succeeded: int
    failed: int
    results: list[dict] = Field(
        description="Each carries `id` and `ok`, then the plan (or its summary) or the problem's fields."
    )


class MatrixRequest(SearchFields):
    """Flight time, distance energy and track length between many points (docs/fleet.md)."""

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        allow_inf_nan=False,
        populate_by_name=True,
        json_schema_extra={
            "examples": [
                {
                    "terrain_id": PAPER_TERRAIN_ID,
                    "points": [{"index": [4, 4, 7]}, {"index": [19, 19, 14]}, {"index": [0, 5, 6]}],
                    "wind": PAPER_VARIABLE["wind"],
                    "objective": "time",
                    "neighborhood": "full26",
                }
            ]
        },
    )

    terrain_id: str | None = Field(
        None,
        min_length=1,
        max_length=100,
        description="Id from `POST /v1/terrains`; leave it out to plan on the service's region.",
    )
    points: list[PointIn] | None = Field(None, min_length=1, description="Sources and destinations alike.")
    sources: list[PointIn] | None = Field(None, min_length=1, description="Rows (with `destinations`).")
    destinations: list[PointIn] | None = Field(None, min_length=1, description="Columns (with `sources`).")
    method: Literal["auto", "pairwise"] = Field(
        "auto", description="`auto`: one-to-many searches where they are exact; `pairwise`: one per pair."
    )
    accuracy: Literal["exact", "bounded"] = Field(
        "exact",
        description="`exact`: every cell is the single plan's. `bounded` (objective `time`, uploaded "
        "terrains): each cell is the time of a path of least time, which may be another of the equally "
        "fast paths than the single plan's, with a proven lower bound in `flight_time_lower_s`; one "
        "search per pair, far fewer expansions in open air (docs/fleet.md).",
    )
    path: Literal["waypoints", "legs"] = Field(
        "waypoints",
        description="What each cell measures: `waypoints`, the lattice path (what POST /v1/plans returns "
        "with `path: waypoints`); `legs`, the straight legs the aircraft flies instead (what POST "
        "/v1/plans returns with `path: legs`). `legs` needs accuracy `exact` and an uploaded terrain "
        "(docs/fleet.md).",
    )
    run_async: bool = Field(
        False, alias="async", description="Answer 202 with a job at once instead of waiting for the matrix."
    )

    @model_validator(mode="after")
    def _exact_for_legs(self) -> MatrixRequest:
        if self.path == "legs" and self.accuracy == "bounded":
            raise ValueError("path legs measures the single plan's legs: it needs accuracy exact")
        return self


class UnreachableOut(_Model):
    """A pair without a result, and why: the code a single plan would answer."""

    source: int
    destination: int
    code: str
    detail: str


class MatrixOut(_Model):
    """Matrices with a row per source and a column per destination; null where a pair has no path."""

    terrain_id: str | None
    method: Literal["one_to_many", "pairwise"] = Field(
        description="How the rows ran: one-to-many searches (where exact), or one search per pair."
    )
    accuracy: Literal["exact", "bounded"] = Field(description="The request's accuracy.")
    path: Literal["waypoints", "legs"] = Field(
        "waypoints", description="The request's path: what the cells measure, the lattice path or the legs."
    )
    searches: int = Field(description="Kernel searches run.")
    sources: list[PointOut | None] = Field(description="Each source as snapped; null off the grid.")
    destinations: list[PointOut | None] = Field(description="Each destination as snapped; null off the grid.")
    flight_time_s: list[list[float | None]]
    distance_energy_j: list[list[float | None]]
    length_m: list[list[float | None]]
    flight_time_lower_s: list[list[float | None]] | None = Field(
        None,
        description="`bounded` accuracy only: per pair a proven lower bound of the least flight time "
        "(s), within a relative 1e-8 of `flight_time_s` (its upper bound, the time of the path found).",
    )
    energy_wh: list[list[float | None]] | None = Field(
        None,
        description="Where the aircraft has an energy model (mass and power curve): per pair the energy "
        "of the path measured (Wh), as a single plan's `energy_wh`; absent otherwise.",
    )
    airspeed_mps: list[list[float | None]] | None = Field(
        None,
        description="With several airspeeds (`aircraft.airspeed_mps` a list or a range): per pair the "
        "airspeed its figures are planned at (m/s), the single plan's best by `airspeed_select`; absent "
        "otherwise.",
    )
    unreachable: list[UnreachableOut]
    expanded: int = Field(description="Expansions of all searches.")
    elapsed_ms: float = Field(
        description="Wall time of the synchronous call, milliseconds; for a job, its rows' times summed."
    )


# ------------------------------------------------------------------------------------------ wind estimate


#: The fastest velocity a telemetry sample may report, m/s per component: far above a spraying UAV's.
#: The wind, the ground velocity less the rotated air velocity (paper Eq. 3), then stays finite (1e308
#: and -1e308 gave a wind of inf, which no JSON holds) and within MAX_WIND_MPS per component
#: (100 + sqrt(3) 100 < 300), so that an estimate's mean series is a wind a plan takes.
MAX_TELEMETRY_MPS = 100.0
TelemetryVec3 = Annotated[
    list[Annotated[Finite, Field(ge=-MAX_TELEMETRY_MPS, le=MAX_TELEMETRY_MPS)]],
    Field(min_length=3, max_length=3),
]


class TelemetrySample(_Model):
    """One telemetry sample (autopilot frames)."""

    t_s: Finite = Field(description="Time, seconds.")
    gps_velocity_ned_mps: TelemetryVec3 = Field(
        description="GPS ground velocity [vn, ve, vd], m/s (each within ±100)."
    )
    body_velocity_mps: TelemetryVec3 = Field(
        description="Air-relative velocity in the body frame [u, v, w] (forward, right, down), m/s "
        "(each within ±100)."
    )
    attitude_rad: Vec3 = Field(description="[roll, pitch, yaw], radians (Z-Y-X).")


#: Two telemetry samples for ``POST /v1/wind/estimate`` (NED velocities, m/s; attitude, rad).
WIND_ESTIMATE_EXAMPLE: JsonDict = {
    "samples": [
        {
            "t_s": 0,
            "gps_velocity_ned_mps": [6.0, 1.0, 0.0],
            "body_velocity_mps": [6.0, 0.0, 0.0],
            "attitude_rad": [0.0, 0.0, 0.0],
        },
        {
            "t_s": 5,
            "gps_velocity_ned_mps": [5.0, 2.0, 0.0],
            "body_velocity_mps": [6.0, 0.0, 0.0],
            "attitude_rad": [0.0, 0.0, 0.1],
        },
    ],
    "bin_s": 10,
}


class WindEstimateRequest(_Model):
    """Telemetry to estimate the wind from (paper Eqs. 3-4)."""

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        allow_inf_nan=False,
        json_schema_extra={"examples": [WIND_ESTIMATE_EXAMPLE]},
    )

    samples: list[TelemetrySample] = Field(min_length=1)
    bin_s: Finite | None = Field(None, gt=0, description="Bin width, seconds, for a mean wind series.")


class WindSampleOut(_Model):
    """A sample's wind."""

    t_s: float
    wind_ned_mps: list[float] = Field(description="Wind [n, e, d], m/s.")
    wind_mps: list[float] = Field(description="Wind in the planning frame [east, north, up], m/s.")


class WindEstimateOut(_Model):
    """Per-sample winds and, with `bin_s`, a series ready for a plan's `wind`."""

    samples: list[WindSampleOut]
    series: WindIn | None = None


# ------------------------------------------------------------------------------------------------- ops


class Problem(BaseModel):
    """RFC 9457 problem details with a stable `code`."""

    model_config = ConfigDict(
        strict=True,
        extra="allow",
        json_schema_extra={
            "examples": [
                {
                    "type": "https://downwind.dev/errors/start-blocked",
                    "title": "Start is inside terrain",
                    "status": 422,
                    "code": "start_blocked",
                    "detail": "voxel [3,4,1] at 10 m lies within the 10 m clearance of the terrain",
                    "figures": {},
                }
            ]
        },
    )

    type: str
    title: str
    status: int
    code: str
    detail: str
    errors: list[dict] | None = None


class Health(_Model):
    """Liveness."""

    status: Literal["ok"]


class Ready(_Model):
    """Readiness: the store and the worker pool."""

    status: Literal["ready", "warming", "unready"]
    store: str = Field(description="`up` or `down: <reason>`.")
    store_kind: str = Field(description="`redis` or `memory`.")
    pool: str = Field(description="`up`, `warming` (loading or compiling the kernel) or `down`.")
    workers: int
    jobs: str = Field("up", description="The job broker: `up` or `down: <reason>` (always `up` when local).")
    jobs_kind: str = Field("local", description="`local` (the in-process pool) or `dramatiq` (a broker).")
    warnings: list[str] = Field(
        default_factory=list, description="What works but risks data, such as a broker without persistence."
    )
    pending: dict[str, int] = Field(
        default_factory=dict,
        description="What this process holds that the store has not taken yet (`plans`, `terrains`): "
        "it goes to the store once the store answers again.",
    )
