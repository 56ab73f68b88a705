"""Rays jump over the macrocells whose values the opacity maps to zero (docs/design.md,
"Macrocells"): the frame stays the reference renderer's to 1e-5, and the samples interpolated
(``samples``) and jumped over (``samples_skipped``) add up to the reference's samples."""

from __future__ import annotations

import numpy as np
import pytest

from render_helpers import tspvol  # noqa: I001  (imports tspvol, retrying while the core is rebuilt)


def blobs(shape, seed=0):
    """Small Gaussian blobs over a faint background: most of the volume below the opacity's
    first point, every 16^3 brick with a blob (so that no item is skipped whole)."""
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    rng = np.random.default_rng(seed)
    field = 0.05 * (1 + np.sin(0.3 * x) * np.cos(0.2 * y))
    centres = [[(b + min(b + 16, n) - 1) / 2 for b in range(0, n, 16)] for n in shape]
    for cz in centres[0]:
        for cy in centres[1]:
            for cx in centres[2]:
                c = np.array([cz, cy, cx]) + rng.uniform(-1.0, 1.0, 3)
                r2 = (z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2
                field = field + rng.uniform(0.6, 1.0) * np.exp(-r2 / 3.0)
    return field[None].astype(np.float32)


@pytest.mark.parametrize("fov, shading, step", [(None, False, 0.5), (35.0, True, 1.0), (None, True, 0.37)])
def test_jumps_keep_the_reference_frame_and_its_samples(fov, shading, step):
    data = blobs((21, 27, 35))
    tree = tspvol.build(data, brick=16, spacing=(1.0, 1.25, 0.8), progress=False)
    lo, hi = tree.value_range
    tf = tspvol.TransferFunction("viridis", [(lo + 0.3 * (hi - lo), 0.0), (hi, 0.4)], range=(lo, hi))
    camera = tspvol.Camera.orbit(tree, azimuth=35, elevation=25, fov=fov)
    r = tspvol.Renderer(tree, 41, 33, camera, tf, step=step, shading=shading)
    frame, reference = r.render(0), r.render_reference(0)
    assert frame.image[..., 3].max() > 0.1, "the frame must not be blank"
    assert np.abs(frame.image - reference.image).max() < 1e-5
    s = frame.stats
    assert s["items_skipped"] == 0
    # Most samples lie in hidden space and are jumped over, yet every one is accounted for.
    assert s["samples_skipped"] > s["samples"] > 0
    assert s["samples"] + s["samples_skipped"] == reference.stats["samples"]
