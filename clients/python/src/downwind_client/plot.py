"""Drawing a plan: a hillshaded terrain map with the track coloured by ground
speed, and beside it the altitude profile along the track over the terrain
and its clearance line.  Needs numpy and matplotlib (``downwind-client[plot]``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np


def load_heights(path: str | Path) -> np.ndarray:
    """A height field (metres, ``[j][i]``, row 0 south) from ``.npy``, ``.json``
    (rows, or an object with ``heights_m``) or ``.asc`` (ESRI ASCII grid,
    whose first row is north: flipped here).  ``null``/nodata become NaN."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".npy":
        return np.asarray(np.load(p, allow_pickle=False), dtype=float)
    if suffix == ".json":
        data = json.loads(p.read_text())
        rows = data["heights_m"] if isinstance(data, dict) else data
        return np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)
    if suffix == ".asc":
        header: dict[str, float] = {}
        lines = p.read_text().split("\n")
        n = 0
        while n < len(lines) and lines[n].split() and lines[n].split()[0][0].isalpha():
            key, value = lines[n].split()[:2]
            header[key.lower()] = float(value)
            n += 1
        grid = np.array([[float(v) for v in ln.split()] for ln in lines[n:] if ln.strip()], dtype=float)
        if "nodata_value" in header:
            grid[grid == header["nodata_value"]] = np.nan
        return grid[::-1]  # ESRI rows run north to south; ours run south to north
    raise ValueError(f"{p}: cannot read heights from {suffix!r} (use .npy, .json or .asc)")


def _track(plan: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Waypoint positions (n, 3) in metres and each leg's ground speed (n-1,) in m/s."""
    wps = plan.get("waypoints") or []
    if len(wps) < 2:
        raise ValueError("the plan has fewer than two waypoints")
    pos = np.array([wp["position_m"] for wp in wps], dtype=float)
    speed = np.array(
        [np.nan if wp.get("ground_speed_mps") is None else wp["ground_speed_mps"] for wp in wps[:-1]],
        dtype=float,
    )
    return pos, speed


def terrain_under(heights: np.ndarray, cell_m: float, xy_m: np.ndarray) -> np.ndarray:
    """Bilinear terrain height (m) under points ``xy_m`` (k, 2) in metres from cell (0, 0)."""
    ny, nx = heights.shape
    fx = np.clip(xy_m[:, 0] / cell_m, 0, nx - 1)
    fy = np.clip(xy_m[:, 1] / cell_m, 0, ny - 1)
    i0 = np.minimum(np.floor(fx).astype(int), nx - 2 if nx > 1 else 0)
    j0 = np.minimum(np.floor(fy).astype(int), ny - 2 if ny > 1 else 0)
    i1, j1 = np.minimum(i0 + 1, nx - 1), np.minimum(j0 + 1, ny - 1)
    tx, ty = fx - i0, fy - j0
    h = np.nan_to_num(heights, nan=np.nanmin(heights) if np.isfinite(heights).any() else 0.0)
    out: np.ndarray = (
        (1 - tx) * (1 - ty) * h[j0, i0]
        + tx * (1 - ty) * h[j0, i1]
        + (1 - tx) * ty * h[j1, i0]
        + tx * ty * h[j1, i1]
    )
    return out


def plot_plan(
    plan: dict[str, Any],
    heights: Any,
    *,
    cell_m: float = 10.0,
    clearance_m: float = 10.0,
    out: str | Path = "plan.png",
    width_px: int = 1400,
    height_px: int = 600,
    dpi: int = 100,
) -> Path:
    """Draw ``plan`` (the API's plan JSON) over ``heights`` (metres, ``[j][i]``)
    and write a PNG of exactly ``width_px`` x ``height_px`` pixels.

    ``cell_m`` is the terrain's horizontal cell (m); ``clearance_m`` (m) draws
    the clearance line above the terrain in the profile.  Returns the path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LightSource, Normalize

    h = np.asarray(heights, dtype=float)
    if h.ndim != 2:
        raise ValueError(f"heights must be 2-D, got shape {h.shape}")
    ny, nx = h.shape
    pos, speed = _track(plan)

    fig, (ax_map, ax_prof) = plt.subplots(
        1, 2, figsize=(width_px / dpi, height_px / dpi), dpi=dpi, gridspec_kw={"width_ratios": [1, 1.5]}
    )
    # Hillshade: light from the north-west, blended with a terrain colour map.
    filled = np.nan_to_num(h, nan=np.nanmin(h) if np.isfinite(h).any() else 0.0)
    ls = LightSource(azdeg=315, altdeg=45)
    # "terrain" without its blue (sea) third: farmland is above sea level.
    land = matplotlib.colors.LinearSegmentedColormap.from_list(
        "land", plt.get_cmap("terrain")(np.linspace(0.25, 1.0, 256))
    )
    rgb = ls.shade(filled, cmap=land, vert_exag=1.0, dx=cell_m, dy=cell_m, blend_mode="soft")
    half = cell_m / 2
    extent = (-half, (nx - 1) * cell_m + half, -half, (ny - 1) * cell_m + half)
    ax_map.imshow(
        rgb, origin="lower", extent=extent, interpolation="bilinear"
    )  # row 0 is south, so origin lower
    norm = Normalize(vmin=float(np.nanmin(speed)), vmax=float(np.nanmax(speed)) + 1e-9)
    segments = np.stack([pos[:-1, :2], pos[1:, :2]], axis=1)
    lc = LineCollection(list(segments), cmap="plasma", norm=norm, linewidths=3)
    lc.set_array(speed)
    # A dark casing under the coloured track keeps it legible on light terrain colours.
    ax_map.plot(pos[:, 0], pos[:, 1], color="black", linewidth=5.5, solid_capstyle="round", zorder=2)
    lc.set_zorder(3)
    ax_map.add_collection(lc)
    ax_map.plot(*pos[0, :2], "o", color="white", markeredgecolor="black", label="start", zorder=4)
    ax_map.plot(
        *pos[-1, :2], "*", color="white", markeredgecolor="black", markersize=12, label="goal", zorder=4
    )
    ax_map.set_xlabel("x (east), m")
    ax_map.set_ylabel("y (north), m")
    ax_map.set_title("track over hillshaded terrain")
    ax_map.contour(
        np.arange(nx) * cell_m,
        np.arange(ny) * cell_m,
        filled,
        levels=8,
        colors="k",
        linewidths=0.4,
        alpha=0.5,
    )
    ax_map.legend(loc="lower right", fontsize="small")
    fig.colorbar(lc, ax=ax_map, label="ground speed, m/s", shrink=0.85)

    # Profile: the track sampled every ~cell_m/4 along its horizontal length.
    dxy = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1)
    s_wp = np.concatenate([[0.0], np.cumsum(dxy)])
    s = np.linspace(0.0, s_wp[-1], max(2, int(s_wp[-1] / (cell_m / 4)) + 1))
    xy = np.column_stack([np.interp(s, s_wp, pos[:, 0]), np.interp(s, s_wp, pos[:, 1])])
    ground = terrain_under(h, cell_m, xy)
    ax_prof.fill_between(
        s,
        0 if np.nanmin(ground) >= 0 else np.nanmin(ground),
        ground,
        color="#8c6d46",
        alpha=0.6,
        label="terrain",
    )
    ax_prof.plot(s, ground + clearance_m, "--", color="#c0392b", label=f"clearance (+{clearance_m:g} m)")
    ax_prof.plot(s_wp, pos[:, 2], "-o", color="#1f4e9c", markersize=3, label="planned altitude")
    ax_prof.set_xlabel("distance along track (horizontal), m")
    ax_prof.set_ylabel("altitude above datum, m")
    metrics = plan.get("metrics") or {}
    ax_prof.set_title(
        f"altitude profile: {metrics.get('length_m', float('nan')):.0f} m, "
        f"{metrics.get('flight_time_s', float('nan')):.1f} s"
    )
    ax_prof.legend(loc="upper left", fontsize="small")
    ax_prof.grid(alpha=0.3)
    energy = [wp.get("energy_wh") for wp in plan.get("waypoints") or []]
    if energy and all(e is not None for e in energy):  # the energy used along the track (an energy model)
        ax_energy = ax_prof.twinx()
        ax_energy.plot(s_wp, energy, "-", color="#27ae60", linewidth=1.5, label="energy used")
        ax_energy.set_ylabel("energy used, Wh", color="#27ae60")
        ax_energy.legend(loc="lower right", fontsize="small")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=dpi, format="png")  # no bbox_inches="tight": keep the exact pixel size
    plt.close(fig)
    return out
