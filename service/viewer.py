"""The plan viewer's page: what it shows of a stored plan, and the HTML that shows it.

The page (``GET /v1/plans/{plan_id}/view``) is drawn in the browser by plotly.js, vendored in
``service/static/viewer/vendor/plotly`` and served by the service itself, so it works with no
internet access. Everything the page needs is computed here and embedded as one JSON document:
the terrain (decimated to at most :data:`MAX_MAP_CELLS` cells, with its hillshade), the ground
under the track for the profile, and the plan itself.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from string import Template
from typing import Any

import numpy as np

#: The viewer's own files and the vendored plotly.js.
STATIC_DIR = Path(__file__).resolve().parent / "static" / "viewer"
PLOTLY_JS = STATIC_DIR / "vendor" / "plotly" / "plotly.min.js"
PLOTLY_VERSION = "4.1.2"
#: Where the app serves :data:`STATIC_DIR` (outside /v1: static files, no API key needed).
ASSETS_URL = "/viewer/assets"

#: The map's height field is decimated to at most this many cells: a 1000 x 1000 DEM would make a
#: 20 MB page, and at screen size a quarter of a million cells is finer than the pixels.
MAX_MAP_CELLS = 250_000
#: The profile samples the ground under the track about this many times per cell.
PROFILE_SAMPLES_PER_CELL = 4
#: The most ground samples along the profile (a 50 km transit at 10 m cells would be 20,000).
MAX_PROFILE_SAMPLES = 4_000
#: The light of the hillshade: from the north-west, 45 degrees up (the cartographic convention).
LIGHT_AZIMUTH_DEG = 315.0
LIGHT_ALTITUDE_DEG = 45.0


def hillshade(
    heights_m: np.ndarray,
    cell_m: float,
    *,
    azimuth_deg: float = LIGHT_AZIMUTH_DEG,
    altitude_deg: float = LIGHT_ALTITUDE_DEG,
) -> np.ndarray:
    """Lambertian hillshade of a height field.

    Parameters
    ----------
    heights_m : ndarray, shape (ny, nx)
        Heights in metres, ``heights_m[j, i]`` with row 0 the southern edge (model.md "Frames and
        units"); NaN for nodata.
    cell_m : float
        Horizontal cell size, metres (the same along x and y).
    azimuth_deg, altitude_deg : float
        Where the light comes from: degrees clockwise from north, and degrees above the horizon.

    Returns
    -------
    ndarray, shape (ny, nx)
        The cosine of the angle between each cell's surface normal and the light, clipped to
        [0, 1] (0: in shadow, 1: facing the light); NaN where the height is NaN.
    """
    h = np.asarray(heights_m, dtype=float)
    if h.ndim != 2:
        raise ValueError(f"heights must be 2-D, got shape {h.shape}")
    filled = np.where(np.isnan(h), np.nanmean(h) if np.isfinite(h).any() else 0.0, h)
    # np.gradient needs two samples per axis; a single row or column is flat along it.
    dz_dy = np.gradient(filled, cell_m, axis=0) if h.shape[0] > 1 else np.zeros_like(filled)
    dz_dx = np.gradient(filled, cell_m, axis=1) if h.shape[1] > 1 else np.zeros_like(filled)
    az, alt = math.radians(azimuth_deg), math.radians(altitude_deg)
    # Unit vector toward the light, east-north-up; the surface normal is (-dz/dx, -dz/dy, 1).
    light = (math.sin(az) * math.cos(alt), math.cos(az) * math.cos(alt), math.sin(alt))
    norm = np.sqrt(dz_dx**2 + dz_dy**2 + 1.0)
    shade = (-dz_dx * light[0] - dz_dy * light[1] + light[2]) / norm
    out: np.ndarray = np.clip(shade, 0.0, 1.0)
    out[np.isnan(h)] = np.nan
    return out


def map_stride(ny: int, nx: int, max_cells: int = MAX_MAP_CELLS) -> int:
    """The step (in cells, along both axes) that keeps a ``ny`` x ``nx`` grid within ``max_cells``."""
    max_cells = max(max_cells, 1)
    stride = max(1, math.ceil(math.sqrt(ny * nx / max_cells)))
    # Each axis keeps ceil(n / stride) cells: the square root's stride may leave one row too many.
    while -(-ny // stride) * -(-nx // stride) > max_cells:
        stride += 1
    return stride


def ground_under(heights_m: np.ndarray, cell_m: float, xy_m: np.ndarray) -> np.ndarray:
    """Bilinear ground height (m) under points ``xy_m`` (k, 2), metres from the first cell's centre.

    Points beyond the grid take the edge's height; NaN (nodata) corners give NaN.
    """
    h = np.asarray(heights_m, dtype=float)
    ny, nx = h.shape
    fx = np.clip(xy_m[:, 0] / cell_m, 0, nx - 1)
    fy = np.clip(xy_m[:, 1] / cell_m, 0, ny - 1)
    i0 = np.minimum(np.floor(fx).astype(int), max(nx - 2, 0))
    j0 = np.minimum(np.floor(fy).astype(int), max(ny - 2, 0))
    i1, j1 = np.minimum(i0 + 1, nx - 1), np.minimum(j0 + 1, ny - 1)
    tx, ty = fx - i0, fy - j0
    out: np.ndarray = (
        (1 - tx) * (1 - ty) * h[j0, i0]
        + tx * (1 - ty) * h[j0, i1]
        + (1 - tx) * ty * h[j1, i0]
        + tx * ty * h[j1, i1]
    )
    return out


def horizontal_distances_m(positions_m: np.ndarray) -> np.ndarray:
    """Cumulative horizontal distance (m) at each of the ``(n, 3)`` positions, from the first."""
    steps = np.linalg.norm(np.diff(positions_m[:, :2], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def profile(
    heights_m: np.ndarray | None, cell_m: float, positions_m: np.ndarray
) -> dict[str, list[float | None]]:
    """The ground along the track for the altitude profile: ``s_m`` (horizontal distance along the
    track, m) and ``ground_m`` (m above the datum) at about :data:`PROFILE_SAMPLES_PER_CELL` samples
    per cell, the waypoints among them. Without a height field both lists are empty."""
    if heights_m is None:
        return {"s_m": [], "ground_m": []}
    s_wp = horizontal_distances_m(positions_m)
    n = int(min(MAX_PROFILE_SAMPLES, max(2, s_wp[-1] / cell_m * PROFILE_SAMPLES_PER_CELL + 1)))
    s = np.union1d(np.linspace(0.0, s_wp[-1], n), s_wp)
    xy = np.column_stack([np.interp(s, s_wp, positions_m[:, 0]), np.interp(s, s_wp, positions_m[:, 1])])
    ground = ground_under(heights_m, cell_m, xy)
    return {"s_m": _floats(s), "ground_m": _floats(ground)}


def wind_series_of(waypoints: list[dict[str, Any]], max_samples: int) -> dict[str, Any]:
    """A plan request's ``wind`` rebuilt from a plan's waypoints: a step series holding each
    waypoint's wind (``wind_mps``, the wind at its arrival time) from that time on.

    For a plan stored without its ``wind``, which keeps only the wind met at each waypoint: a
    change between two waypoints moves to the later one. At most ``max_samples`` samples: past
    that, evenly spaced changes are kept.
    """
    samples: list[dict[str, Any]] = []
    for wp in waypoints:
        vector = [float(v) for v in wp["wind_mps"]]
        if samples and samples[-1]["vector_mps"] == vector:
            continue
        t = 0.0 if not samples else float(wp["t_s"])
        if samples and t <= samples[-1]["t_s"]:  # two waypoints at one time: the later wind holds
            samples[-1]["vector_mps"] = vector
            continue
        samples.append({"t_s": t, "vector_mps": vector})
    if not samples:
        samples = [{"t_s": 0.0, "vector_mps": [0.0, 0.0, 0.0]}]
    if len(samples) > max_samples:
        keep = np.unique(np.linspace(0, len(samples) - 1, max_samples).round().astype(int))
        samples = [samples[k] for k in keep]
    return {"interpolation": "step", "samples": samples}


def classic_request(plan: dict[str, Any], max_wind_samples: int) -> dict[str, Any]:
    """The request that re-plans ``plan``'s classic comparison: the paper's classic A* (weighted,
    λ = (1, 0), Eq. 9's heuristic; model.md "The weighted objective") between the same voxels, on
    the same terrain, with the neighbourhood the plan used, in the wind it planned in (its ``wind``;
    a plan stored without one: the wind its waypoints met, :func:`wind_series_of`).

    The plan does not keep its aircraft or flight model, so the defaults fly it.
    """
    neighborhood = plan["search"]["neighborhood"]
    return {
        **({} if plan.get("terrain_id") is None else {"terrain_id": plan["terrain_id"]}),
        "start": {"index": plan["start"]["index"]},
        "goal": {"index": plan["goal"]["index"]},
        "wind": plan.get("wind") or wind_series_of(plan["waypoints"], max_wind_samples),
        "objective": "weighted",
        "weights": {"lambda1": 1.0, "lambda2": 0.0},
        "heuristic": "paper",
        "wind_cost": "paper",
        # A shared column makes forward17 search full26 by itself (model.md "Search").
        "neighborhood": "forward17" if neighborhood == "full26" else neighborhood,
        # The classic comparison is the classic A*'s lattice path, not shortened into legs.
        "path": "voxels" if plan["path"] == "voxels" else "waypoints",
    }


def classic_note(plan: dict[str, Any], classic: dict[str, Any]) -> str | None:
    """A sentence for the page when the re-planned classic path is not the one the plan compared
    against, else None.

    The classic A* weighs no wind (λ2 = 0), so the wind moves its path only where it makes a step
    infeasible; its track length and Eq. 7 energy then identify the path. Its flight time does
    not (a plan stored without its ``wind`` is re-planned in a wind rebuilt from its waypoints,
    which holds each change from the next waypoint on), so the page shows the plan's own classic
    figures, and the re-plan gives only the path drawn.
    """
    own = (plan.get("classic") or {}).get("metrics")
    if own is None:
        return None
    again = classic["metrics"]
    keys = ("length_m", "distance_energy_j", "climb_m", "descent_m")
    if all(math.isclose(own[k], again[k], rel_tol=1e-9, abs_tol=1e-6) for k in keys):
        return None
    return (
        f"The classic path drawn ({again['length_m']:.1f} m) is not the one the plan compared against "
        f"({own['length_m']:.1f} m): a stored plan keeps neither its aircraft nor its flight model, and "
        "the re-plan used the defaults. The figures are the plan's own comparison."
    )


def _floats(values: Any) -> list[float | None]:
    """JSON-ready floats, NaN as null."""
    return [None if not math.isfinite(v) else float(v) for v in np.asarray(values, dtype=float).ravel()]


def _grid(values: np.ndarray, digits: int) -> list[list[float | None]]:
    """Rows of JSON-ready floats rounded to ``digits`` (the page needs no more), NaN as null."""
    rounded = np.round(values, digits)
    return [[None if math.isnan(v) else float(v) for v in row] for row in rounded.tolist()]


def terrain_layer(heights_m: np.ndarray, meta: dict[str, Any]) -> dict[str, Any]:
    """The map's terrain: the decimated height field, its hillshade and where its cells lie.

    ``x_m[i]`` and ``y_m[j]`` are the cell centres, metres from the first cell's centre, of the
    decimated grid's column i and row j (row 0 south), as ``position_m`` measures them.
    """
    cell_m = float(meta["cell_m"])
    ny, nx = heights_m.shape
    stride = map_stride(ny, nx)
    coarse = heights_m[::stride, ::stride]
    return {
        "cell_m": cell_m,
        "stride": stride,
        "x_m": [i * cell_m for i in range(0, nx, stride)],
        "y_m": [j * cell_m for j in range(0, ny, stride)],
        "heights_m": _grid(coarse, 2),
        "hillshade": _grid(hillshade(coarse, cell_m * stride), 3),
        "clearance_m": float(meta["clearance_m"]),
        "height_range_m": meta.get("height_range_m"),
        "bounds_lonlat": meta.get("bounds_lonlat"),
        "epsg": meta.get("epsg"),
    }


def page_data(
    plan: dict[str, Any],
    *,
    heights_m: np.ndarray | None,
    meta: dict[str, Any] | None,
    classic: dict[str, Any] | None = None,
    note: str | None = None,
) -> dict[str, Any]:
    """Everything the page draws: the plan, its terrain layer and ground profile, and the re-planned
    classic path (with its profile) when asked.

    Without a height field (a plan on the service's region) the ground comes from the waypoints'
    own altitudes above the ground, and the map has no terrain layer.
    """
    positions = np.array([wp["position_m"] for wp in plan["waypoints"]], dtype=float)
    cell_m = float(meta["cell_m"]) if meta else 1.0
    data: dict[str, Any] = {
        "plan": plan,
        "terrain": None if heights_m is None or meta is None else terrain_layer(heights_m, meta),
        "clearance_m": None if meta is None else float(meta["clearance_m"]),
        "profile": profile(heights_m, cell_m, positions),
        "classic": None,
    }
    if classic is not None:
        classic_positions = np.array([wp["position_m"] for wp in classic["waypoints"]], dtype=float)
        data["classic"] = {
            "plan_id": classic["plan_id"],
            "waypoints": classic["waypoints"],
            "metrics": classic["metrics"],
            "profile": profile(heights_m, cell_m, classic_positions),
            "note": note,
        }
    return data


def _script_json(data: dict[str, Any]) -> str:
    """JSON safe inside a ``<script>`` element: no ``</script>``, no ``<!--``."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def render(data: dict[str, Any], *, standalone: bool = False) -> str:
    """The page's HTML.

    With ``standalone`` the scripts and styles are inlined (about 5 MB): the file then opens from
    disk, with no service at all. Otherwise they load from :data:`ASSETS_URL`.
    """
    template = Template((STATIC_DIR / "viewer.html").read_text())
    if standalone:
        assets = (
            f"<style>{(STATIC_DIR / 'viewer.css').read_text()}</style>\n"
            f"<script>{PLOTLY_JS.read_text()}</script>\n"
            f"<script>{(STATIC_DIR / 'viewer.js').read_text()}</script>"
        )
    else:
        assets = (
            f'<link rel="stylesheet" href="{ASSETS_URL}/viewer.css">\n'
            f'<script src="{ASSETS_URL}/vendor/plotly/plotly.min.js"></script>\n'
            f'<script src="{ASSETS_URL}/viewer.js"></script>'
        )
    return template.substitute(
        title=f"Downwind plan {data['plan']['plan_id']}", assets=assets, data=_script_json(data)
    )
