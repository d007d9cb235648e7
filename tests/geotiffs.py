"""Synthetic DEM files for the region tests: a GeoTIFF, and the same region as four GeoTIFFs in a
folder with a VRT over them."""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np
import rasterio
from rasterio.transform import from_origin

UTM = "EPSG:32633"
NODATA = -9999.0


def write_geotiff(
    path: Path,
    heights_south_up: np.ndarray,
    west: float,
    north: float,
    *,
    tiled: bool = True,
    nodata: float = NODATA,
    crs: str | None = UTM,
    cell: float = 10.0,
) -> Path:
    """Write south-up heights (NaN = nodata) as a float32 GeoTIFF, rows north first."""
    north_up = np.where(np.isnan(heights_south_up), nodata, heights_south_up)[::-1]
    ny, nx = north_up.shape
    profile = dict(
        driver="GTiff",
        width=nx,
        height=ny,
        count=1,
        dtype="float32",
        nodata=nodata,
        transform=from_origin(west, north, cell, cell),
    )
    if crs is not None:
        profile["crs"] = crs
    if tiled:
        profile.update(tiled=True, blockxsize=64, blockysize=64)
    with rasterio.open(path, "w", **profile) as ds:
        ds.write(north_up.astype("float32"), 1)
    return path


def write_quads(
    root: Path,
    heights_south_up: np.ndarray,
    west: float,
    north: float,
    split: tuple[int, int],
    *,
    cell: float = 10.0,
    untiled: tuple[str, ...] = (),
) -> tuple[Path, Path]:
    """The region cut at north-up ``split`` = (row, column) into four GeoTIFFs in ``root/quads`` (named
    ``a_nw``, ``b_ne``, ``c_sw``, ``d_se``; those in ``untiled`` written in strips), and
    ``root/mosaic.vrt`` over them.  Returns ``(folder, vrt)``."""
    ny, nx = heights_south_up.shape
    split_row, split_col = split
    quads = root / "quads"
    quads.mkdir(parents=True, exist_ok=True)
    north_up = heights_south_up[::-1]
    sources = []
    for name, rows, cols in [
        ("a_nw", slice(0, split_row), slice(0, split_col)),
        ("b_ne", slice(0, split_row), slice(split_col, nx)),
        ("c_sw", slice(split_row, ny), slice(0, split_col)),
        ("d_se", slice(split_row, ny), slice(split_col, nx)),
    ]:
        part = north_up[rows, cols][::-1]  # back to south-up for write_geotiff
        west_p, north_p = west + cols.start * cell, north - rows.start * cell
        write_geotiff(quads / f"{name}.tif", part, west_p, north_p, tiled=name not in untiled, cell=cell)
        size = f'xSize="{part.shape[1]}" ySize="{part.shape[0]}"'
        sources.append(
            f'<SimpleSource><SourceFilename relativeToVRT="1">quads/{name}.tif</SourceFilename>'
            f'<SourceBand>1</SourceBand><SrcRect xOff="0" yOff="0" {size}/>'
            f'<DstRect xOff="{cols.start}" yOff="{rows.start}" {size}/></SimpleSource>'
        )
    with rasterio.open(quads / "a_nw.tif") as ds:
        wkt = ds.crs.to_wkt()
    vrt = root / "mosaic.vrt"
    vrt.write_text(
        f'<VRTDataset rasterXSize="{nx}" rasterYSize="{ny}"><SRS>{escape(wkt)}</SRS>'
        f"<GeoTransform>{west}, {cell}, 0, {north}, 0, {-cell}</GeoTransform>"
        f'<VRTRasterBand dataType="Float32" band="1"><NoDataValue>{NODATA}</NoDataValue>'
        + "".join(sources)
        + "</VRTRasterBand></VRTDataset>"
    )
    return quads, vrt
