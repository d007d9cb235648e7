"""Drawing a plan: a hillshaded terrain map with the track coloured by ground
speed, and beside it the altitude profile along the track over the terrain
and its clearance line.  Needs numpy and matplotlib (``downwind-client[plot]``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

#: The usable battery's line over the energy used (``battery.usable_wh``).
BATTERY_COLOUR = "#8e44ad"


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


def classic_request(plan: dict[str, Any]) -> dict[str, Any]:
    """A ``POST /v1/plans`` body for the paper's classic A* (weighted, λ = (1, 0)) between ``plan``'s
    voxels, on its terrain and neighbourhood, in the wind it planned in (its ``wind``; for a plan
    without one, the wind its waypoints met, each waypoint's from its arrival time on). The classic
    A* weighs no wind, so this re-plans the path that ``compare_classic`` compared against."""
    neighborhood = (plan.get("search") or {}).get("neighborhood", "forward17")
    return {
        **({} if plan.get("terrain_id") is None else {"terrain_id": plan["terrain_id"]}),
        "start": {"index": plan["start"]["index"]},
        "goal": {"index": plan["goal"]["index"]},
        "wind": plan.get("wind") or _wind_met(plan),
        "objective": "weighted",
        "weights": {"lambda1": 1.0, "lambda2": 0.0},
        "neighborhood": "forward17" if neighborhood == "full26" else neighborhood,
        "path": "waypoints",  # the classic A*'s lattice path, as the comparison measured it
    }


def _wind_met(plan: dict[str, Any]) -> dict[str, Any]:
    """A step wind of the wind met at each waypoint, from its arrival time on."""
    samples: list[dict[str, Any]] = []
    for wp in plan["waypoints"]:
        vector = [float(v) for v in wp["wind_mps"]]
        if samples and samples[-1]["vector_mps"] == vector:
            continue
        t = 0.0 if not samples else float(wp["t_s"])
        if samples and t <= samples[-1]["t_s"]:
            samples[-1]["vector_mps"] = vector
            continue
        samples.append({"t_s": t, "vector_mps": vector})
    return {"interpolation": "step", "samples": samples[:1000]}


def wind_timeline(plan: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, str, np.ndarray]:
    """The wind over the flight, for the timeline: times (s from departure to arrival), the wind
    then (``(n, 3)`` m/s), how to draw between them (``"step"`` or ``"linear"``) and the times it
    changes (s). From the series the plan planned in (its ``wind``), so a change shows when it
    happens; for a plan without one, or a gridded field, the wind met at each waypoint, whose
    changes show at the next waypoint."""
    wps = plan["waypoints"]
    arrival = float(wps[-1]["t_s"])
    series = (plan.get("wind") or {}).get("samples")
    if not series:
        t = np.array([w["t_s"] for w in wps], dtype=float)
        wind = np.array([w["wind_mps"] for w in wps], dtype=float)
        changed = np.any(np.diff(wind, axis=0) != 0, axis=1)
        return t, wind, "step", t[1:][changed]
    t_samples = np.array([s["t_s"] for s in series], dtype=float)
    vectors = np.array([s["vector_mps"] for s in series], dtype=float)
    inside = (t_samples > 0) & (t_samples < arrival)
    t = np.concatenate([[0.0], t_samples[inside], [arrival]])
    how = plan["wind"].get("interpolation", "step")
    if how == "linear":  # before the first sample the first holds, after the last the last
        wind = np.column_stack([np.interp(t, t_samples, vectors[:, d]) for d in range(3)])
    else:
        wind = vectors[np.maximum(np.searchsorted(t_samples, t, side="right") - 1, 0)]
    return t, wind, how, t_samples[inside]


def speed_range(speeds: np.ndarray) -> tuple[float, float]:
    """The colour range of the ground speed, m/s: whole m/s around the speeds flown, at least 1 m/s
    wide, so that a spread of a few tenths does not look like a range from slow to fast."""
    known = speeds[np.isfinite(speeds)]
    if known.size == 0:
        return 0.0, 1.0
    lo, hi = float(np.floor(known.min())), float(np.ceil(known.max()))
    return lo, max(hi, lo + 1.0)


def lonlat_fit(plan: dict[str, Any]) -> np.ndarray | None:
    """``[[a, b, c], [d, e, f]]`` with lon = a + b·x + c·y and lat = d + e·x + f·y (degrees, x and
    y in metres), fitted to the waypoints that carry ``lonlat``; None without three of them off one
    line. Over a field or a farm the terrain's projection is that close to affine."""
    wps = [w for w in plan.get("waypoints") or [] if w.get("lonlat")]
    if len(wps) < 3:
        return None
    xy1 = np.array([[1.0, w["position_m"][0], w["position_m"][1]] for w in wps])
    if np.linalg.matrix_rank(xy1) < 3:
        return None
    ll = np.array([w["lonlat"] for w in wps], dtype=float)
    coef, *_ = np.linalg.lstsq(xy1, ll, rcond=None)
    fit: np.ndarray = coef.T
    return fit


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
    classic: dict[str, Any] | None = None,
) -> Path:
    """Draw ``plan`` (the API's plan JSON) over ``heights`` (metres, ``[j][i]``)
    and write a PNG of exactly ``width_px`` x ``height_px`` pixels.

    The map shows the hillshaded terrain with contours, the track coloured by ground speed and
    the wind (arrows where the air goes) at the waypoints; its axes are longitude and latitude
    when the waypoints carry ``lonlat``, else metres east and north of the first cell's centre.
    Beside it: the altitude profile over the ground and its clearance, and the wind and ground
    speed along the timeline. ``classic`` (a plan JSON of the classic A* between the same points)
    is drawn dashed on the map and the profile. ``cell_m`` is the terrain's horizontal cell (m);
    ``clearance_m`` (m) the clearance line above the terrain. Returns the path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LightSource, Normalize
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    h = np.asarray(heights, dtype=float)
    if h.ndim != 2:
        raise ValueError(f"heights must be 2-D, got shape {h.shape}")
    ny, nx = h.shape
    pos, speed = _track(plan)
    wps = plan["waypoints"]

    fig = plt.figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
    grid = fig.add_gridspec(2, 2, width_ratios=[1, 1.3], height_ratios=[1.5, 1])
    ax_map = fig.add_subplot(grid[:, 0])
    ax_prof = fig.add_subplot(grid[0, 1])
    ax_wind = fig.add_subplot(grid[1, 1])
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
    ax_map.imshow(rgb, origin="lower", extent=extent, interpolation="bilinear")  # row 0 is south
    lo, hi = speed_range(speed)
    norm = Normalize(vmin=lo, vmax=hi)
    segments = np.stack([pos[:-1, :2], pos[1:, :2]], axis=1)
    lc = LineCollection(list(segments), cmap="viridis", norm=norm, linewidths=3)
    lc.set_array(speed)
    # A dark casing under the coloured track keeps it legible on light terrain colours.
    ax_map.plot(pos[:, 0], pos[:, 1], color="black", linewidth=5.5, solid_capstyle="round", zorder=2)
    lc.set_zorder(3)
    ax_map.add_collection(lc)
    classic_pos = None
    if classic is not None:
        classic_pos = np.array([w["position_m"] for w in classic["waypoints"]], dtype=float)
        ax_map.plot(
            classic_pos[:, 0],
            classic_pos[:, 1],
            "--",
            color="#d35400",
            linewidth=2.2,
            zorder=2.5,
            label="classic A*",
        )
    ax_map.plot(*pos[0, :2], "o", color="white", markeredgecolor="black", label="start", zorder=4)
    ax_map.plot(
        *pos[-1, :2], "*", color="white", markeredgecolor="black", markersize=12, label="goal", zorder=4
    )
    # The wind at each waypoint (its arrival time), pointing where the air goes.
    wind = np.array([w["wind_mps"] for w in wps], dtype=float)
    if np.hypot(wind[:, 0], wind[:, 1]).max() > 0:
        ax_map.quiver(
            pos[:, 0],
            pos[:, 1],
            wind[:, 0],
            wind[:, 1],
            color="#1565c0",
            zorder=5,
            width=0.006,
            label="wind (where the air goes)",
        )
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
    fit = lonlat_fit(plan)
    cx, cy = (extent[0] + extent[1]) / 2, (extent[2] + extent[3]) / 2
    if fit is not None:
        # Degrees along the map's centre lines, from the waypoints' own lon/lat.
        ax_map.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{fit[0] @ [1.0, x, cy]:.4f}"))
        ax_map.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{fit[1] @ [1.0, cx, y]:.4f}"))
        ax_map.set_xlabel("longitude, degrees")
        ax_map.set_ylabel("latitude, degrees")
    else:
        ax_map.set_xlabel("x (east), m")
        ax_map.set_ylabel("y (north), m")
    # Few ticks, so that long labels (a 17.5 km terrain's 17500, or 8.6533) never run together.
    ax_map.xaxis.set_major_locator(MaxNLocator(nbins=4))
    ax_map.yaxis.set_major_locator(MaxNLocator(nbins=5))
    ax_map.legend(loc="lower right", fontsize="small")
    fig.colorbar(lc, ax=ax_map, label="ground speed, m/s", shrink=0.85)

    # Profile: the track sampled every ~cell_m/4 along its horizontal length.
    def along(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        dxy = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
        s_wp = np.concatenate([[0.0], np.cumsum(dxy)])
        s = np.linspace(0.0, s_wp[-1], max(2, int(s_wp[-1] / (cell_m / 4)) + 1))
        xy = np.column_stack([np.interp(s, s_wp, p[:, 0]), np.interp(s, s_wp, p[:, 1])])
        return s_wp, s, terrain_under(h, cell_m, xy)

    s_wp, s, ground = along(pos)
    tops = [pos[:, 2].max(), np.nanmax(ground) + clearance_m]
    bottom = np.nanmin(ground)
    if classic_pos is not None:
        c_wp, _, _ = along(classic_pos)
        ax_prof.plot(c_wp, classic_pos[:, 2], "--", color="#d35400", linewidth=1.8, label="classic A*")
        tops.append(classic_pos[:, 2].max())
    # The axis spans what is drawn, ground to the highest line, not the datum up: no empty half.
    pad = max(5.0, 0.08 * (max(tops) - bottom))
    ax_prof.fill_between(s, bottom - pad, ground, color="#8c6d46", alpha=0.6, label="terrain")
    ax_prof.plot(s, ground + clearance_m, "--", color="#c0392b", label=f"clearance (+{clearance_m:g} m)")
    ax_prof.plot(s_wp, pos[:, 2], "-o", color="#1f4e9c", markersize=3, label="planned altitude")
    ax_prof.set_ylim(bottom - pad, max(tops) + pad)
    ax_prof.set_xlim(0, s_wp[-1])
    ax_prof.set_xlabel("distance along track (horizontal), m")
    ax_prof.set_ylabel("altitude above datum, m")
    ax_prof.xaxis.set_major_locator(MaxNLocator(nbins=6))
    metrics = plan.get("metrics") or {}
    ax_prof.set_title(
        f"altitude profile: {metrics.get('length_m', float('nan')):.0f} m, "
        f"{metrics.get('flight_time_s', float('nan')):.1f} s"
    )
    ax_prof.legend(loc="upper left", fontsize="x-small", ncols=2)
    ax_prof.grid(alpha=0.3)
    energy = [wp.get("energy_wh") for wp in wps]
    if energy and all(e is not None for e in energy):  # the energy used along the track (an energy model)
        ax_energy = ax_prof.twinx()
        ax_energy.plot(s_wp, energy, "-", color="#27ae60", linewidth=1.5, label="energy used")
        battery = plan.get("battery")
        if battery:  # what the battery may give before its reserve: the line the energy must stay under
            usable = battery["usable_wh"]
            ax_energy.axhline(
                usable,
                color=BATTERY_COLOUR,
                linestyle="--",
                linewidth=1.5,
                label=f"usable battery, {usable:.1f} Wh",
            )
            ax_energy.set_ylim(0, 1.08 * max(usable, max(energy)))
        ax_energy.set_ylabel("energy used, Wh", color="#27ae60")
        ax_energy.legend(loc="lower right", fontsize="small")

    # The wind over time, changing when it changes (wind_timeline), and each leg's ground speed on
    # leaving its waypoint.
    t_wind, wind_then, how, changes = wind_timeline(plan)
    style = "steps-post" if how == "step" else "default"
    speed_then = np.hypot(wind_then[:, 0], wind_then[:, 1])
    shear = (plan.get("wind") or {}).get("shear")
    # with a shear the samples are the wind at their reference height, and each voxel scales them
    at = f" at {shear.get('reference_height_m', 10.0):g} m AGL" if shear else ""
    ax_wind.plot(t_wind, speed_then, drawstyle=style, color="#1565c0", label=f"wind speed{at}")
    ax_wind.plot(t_wind, wind_then[:, 0], drawstyle=style, color="#7cb342", linestyle=":", label="east")
    ax_wind.plot(t_wind, wind_then[:, 1], drawstyle=style, color="#8e24aa", linestyle=":", label="north")
    for n, t_change in enumerate(changes):
        label = None if n else "wind changes"
        ax_wind.axvline(t_change, color="0.45", linewidth=0.8, linestyle="--", label=label)
    t = np.array([w["t_s"] for w in wps], dtype=float)
    # The last leg's speed holds to the goal (the goal itself has none).
    ax_wind.step(t, np.append(speed, speed[-1]), where="post", color="#21918c", label="ground speed")
    ax_wind.set_xlabel("time since departure, s")
    ax_wind.set_ylabel("m/s")
    ax_wind.set_xlim(0, t[-1])
    ax_wind.legend(loc="best", fontsize="x-small", ncols=3)
    ax_wind.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=dpi, format="png")  # no bbox_inches="tight": keep the exact pixel size
    plt.close(fig)
    return out
