"""A real-format example file: a synthetic ocean in NetCDF, as a model would write it.

``python -m tspvol.example ocean.nc`` (or :func:`write_ocean`) writes ``temperature`` in
degrees Celsius on a grid in metres (2 km across, 250 m deep per voxel) with a CF time
coordinate in days, and land and the sea floor as ``_FillValue`` (missing voxels): warm-core
eddies drifting west over a thermocline, beside a coast and around an island. It is what the
README's walkthrough reads, and it exercises what real simulation output needs: physical
units, anisotropic spacing, masks, metadata.
"""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["ocean", "write_ocean", "OCEAN_SPACING"]

#: Grid spacing of the example in metres (x, y, z).
OCEAN_SPACING = (2000.0, 2000.0, 250.0)


def ocean(nx: int = 96, ny: int = 72, nz: int = 20, steps: int = 24, seed: int = 0) -> np.ndarray:
    """Sea temperature (degrees C), ``(steps, nz, ny, nx)`` float32 with NaN on land and below
    the sea floor; z = 0 is the deepest level."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 1.0, nx)[None, None, :]
    y = np.linspace(0.0, 1.0, ny)[None, :, None]
    depth = (1.0 - np.linspace(0.0, 1.0, nz))[:, None, None]  # 1 at the bottom, 0 at the top
    # Sea floor: deeper in the middle of the basin, with a ridge; land: a coast in the east
    # and an island.
    floor = 0.55 + 0.4 * np.sin(np.pi * x) * np.sin(np.pi * y) - 0.15 * np.exp(-((x - 0.35) / 0.05) ** 2)
    island = ((x - 0.3) / 0.06) ** 2 + ((y - 0.65) / 0.09) ** 2 < 1.0
    land = (x > 0.86 + 0.04 * np.sin(6.0 * y)) | island
    wet = (depth <= floor) & ~land
    centres = rng.uniform([0.45, 0.15], [0.8, 0.85], size=(5, 2))
    radii = rng.uniform(0.05, 0.1, size=5)
    out = np.empty((steps, nz, ny, nx), np.float32)
    for t in range(steps):
        drift = 0.25 * t / max(steps - 1, 1)  # westward
        temperature = 4.0 + 18.0 * np.exp(-depth / 0.25)
        for (cx, cy), r in zip(centres, radii):
            r2 = ((x - (cx - drift)) ** 2 + (y - cy - 0.03 * np.sin(7.0 * t / steps)) ** 2) / r**2
            temperature = temperature + 4.0 * np.exp(-r2) * np.exp(-depth / 0.4)
        out[t] = np.where(wet, temperature, np.nan)
    return out


def write_ocean(path, **kwargs) -> str:
    """Writes :func:`ocean` to a NetCDF file at ``path`` (needs ``pip install 'tspvol[io]'``)."""
    from .readers.base import optional_import

    xr = optional_import("xarray", "writing the example NetCDF file")
    data = ocean(**kwargs)
    steps, nz, ny, nx = data.shape
    sx, sy, sz = OCEAN_SPACING
    dataset = xr.Dataset(
        {"temperature": (("time", "z", "y", "x"), data,
                         {"units": "degC", "long_name": "sea water temperature", "standard_name": "sea_water_temperature"})},
        coords={
            "time": ("time", np.arange(steps, dtype=np.float64) * 2.0, {"units": "days", "axis": "T"}),
            "z": ("z", -sz * (nz - 1) + sz * np.arange(nz), {"units": "m", "axis": "Z", "positive": "up"}),
            "y": ("y", sy * np.arange(ny), {"units": "m", "axis": "Y"}),
            "x": ("x", sx * np.arange(nx), {"units": "m", "axis": "X"}),
        },
        attrs={"title": "tspvol example: warm-core eddies in a basin", "Conventions": "CF-1.8"},
    )
    encoding = {"temperature": {"_FillValue": np.float32(-999.0), "dtype": "float32"}}
    dataset.to_netcdf(path, encoding=encoding)
    return str(path)


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        sys.exit("usage: python -m tspvol.example OUT.nc")
    print(f"wrote {write_ocean(args[0])}")


if __name__ == "__main__":
    main()
