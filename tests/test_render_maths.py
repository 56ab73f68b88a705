"""The rendering maths checked against expectations worked out by hand from DESIGN.md and
docs/design.md, not against the shared ray march (which both renderers use):

- orientation: an asymmetric bright object must land in the image quadrants that the camera
  convention puts it in, for cameras on each side, orthographic and perspective, so that a
  mirrored, flipped or transposed image fails;
- shading: Blinn-Phong on a linear field, one pixel against its closed form.
"""

from __future__ import annotations

import numpy as np
import pytest

from render_helpers import tspvol

# --------------------------------------------------------------------------- orientation
# A non-cubic grid (odd sizes) with anisotropic spacing.
NX, NY, NZ = 21, 15, 11
SPACING = (1.5, 0.75, 1.0)
W, H = 64, 48  # not square, so a transposed image has the wrong aspect


def corner_object() -> np.ndarray:
    """Value 1 on three bars meeting at an elbow near the corner (high x, low y, high z) of
    the grid and running from it along -x, +y and -z past the middle, 0 elsewhere: from any
    axis two bars show, an L whose elbow is in one quadrant and whose opposite quadrant is
    empty."""
    fx = np.arange(NX)[None, None, :] / (NX - 1)
    fy = np.arange(NY)[None, :, None] / (NY - 1)
    fz = np.arange(NZ)[:, None, None] / (NZ - 1)
    ex, ey, ez = (fx >= 0.7) & (fx <= 0.9), (fy >= 0.1) & (fy <= 0.3), (fz >= 0.7) & (fz <= 0.9)
    bar_x = (fx >= 0.1) & (fx <= 0.9) & ey & ez
    bar_y = ex & (fy >= 0.1) & (fy <= 0.9) & ez
    bar_z = ex & ey & (fz >= 0.1) & (fz <= 0.9)
    return (bar_x | bar_y | bar_z).astype(np.float32)[None]


# DESIGN.md: the eye lies in direction (cos(el) sin(az), sin(el), cos(el) cos(az)) from the
# centre, up = +y (+z looking straight down or up), image x = forward x up, row 0 the top; so
# the image's up is right x forward. By hand, with F the direction the camera looks in:
#   from +z (az 0):     F = -z, right = -z x +y = +x, up = +y
#   from -z (az 180):   F = +z, right = +z x +y = -x, up = +y
#   from +x (az 90):    F = -x, right = -x x +y = -z, up = +y
#   from above (el 90): F = -y, up given +z, right = -y x +z = -x, up = -x x -y = +z
#   from below (el -90): F = +y, up given +z, right = +y x +z = +x, up = +x x +y = +z
# The elbow sits at (+x, -y, +z) from the centre, so its quadrant is (sign(right . (1, -1, 1)),
# sign(up . (1, -1, 1))); the quadrant opposite it is empty.
VIEWS = {
    "from +z": ((0.0, 0.0), "bottom-right", "top-left"),
    "from -z": ((180.0, 0.0), "bottom-left", "top-right"),
    "from +x": ((90.0, 0.0), "bottom-left", "top-right"),
    "from above": ((0.0, 90.0), "top-left", "bottom-right"),
    "from below": ((0.0, -90.0), "top-right", "bottom-left"),
}


@pytest.fixture(scope="module")
def corner_tree():
    return tspvol.build(corner_object(), brick=8, spacing=SPACING, progress=False)


def bright_quadrants(mask: np.ndarray) -> dict[str, int]:
    """Bright pixels per quadrant (row 0 the top)."""
    top, bottom = mask[: H // 2], mask[H // 2:]
    return {"top-left": int(top[:, : W // 2].sum()), "top-right": int(top[:, W // 2:].sum()),
            "bottom-left": int(bottom[:, : W // 2].sum()), "bottom-right": int(bottom[:, W // 2:].sum())}


def render_both(tree, camera):
    tf = tspvol.TransferFunction("gray", [(0.0, 0.0), (0.5, 0.0), (1.0, 0.9)], range=(0.0, 1.0))
    r = tspvol.Renderer(tree, tspvol.RenderSettings(W, H, camera=camera, transfer_function=tf))
    return r.render(0, 0.0, 0.0), r.render_reference(0)


@pytest.mark.parametrize("fov", [None, 40.0], ids=["orthographic", "perspective"])
@pytest.mark.parametrize("view", list(VIEWS))
def test_the_object_lands_in_the_quadrants_of_the_camera_convention(corner_tree, view, fov):
    (azimuth, elevation), elbow, empty = VIEWS[view]
    camera = tspvol.Camera.orbit(corner_tree, azimuth=azimuth, elevation=elevation, fov=fov)
    for frame in render_both(corner_tree, camera):
        counts = bright_quadrants(frame.image[..., 3] > 0.3)
        assert counts[empty] == 0, (view, counts)
        assert counts[elbow] == max(counts.values()) > 0, (view, counts)
        # The two bars seen from this side reach the quadrants beside the elbow's.
        assert all(n > 0 for q, n in counts.items() if q not in (elbow, empty)), (view, counts)


def test_the_image_has_the_world_aspect_of_the_object(corner_tree):
    """From +z, orthographic: the bright box spans 0.8 of the grid's x extent across and 0.8 of
    its y extent down, in world units (spacing applied, not swapped)."""
    camera = tspvol.Camera.orbit(corner_tree, azimuth=0.0, elevation=0.0)
    pixel = camera.height / H  # world units per pixel (square pixels)
    for frame in render_both(corner_tree, camera):
        rows, cols = np.nonzero(frame.image[..., 3] > 0.3)
        width = (cols.max() - cols.min() + 1) * pixel
        height = (rows.max() - rows.min() + 1) * pixel
        want_w = 0.8 * (NX - 1) * SPACING[0]
        want_h = 0.8 * (NY - 1) * SPACING[1]
        assert width == pytest.approx(want_w, rel=0.12) and height == pytest.approx(want_h, rel=0.2), (width, height)


# --------------------------------------------------------------------------- shading
# docs/design.md: Blinn-Phong with a head light (light and half vector along the view ray),
# two-sided |n . l|, ambient 0.3, diffuse 0.7, specular 0.25, exponent 24, the lit colour
# clamped to 1; the gradient is the central difference one voxel either side, in world units.
AMBIENT, DIFFUSE, SPECULAR, EXPONENT = 0.3, 0.7, 0.25, 24
# Anisotropic, so that the gradient's scaling into world units shows; the voxel length l (the
# smallest spacing) is 1, so dt = STEP and alpha is per world unit whether the step counts in
# voxel lengths or in world units (the l != 1 case is test_step_and_opacity_count_in_voxel_lengths).
SX, SY, SZ = 1.0, 1.25, 1.5
GX, GY, GZ = 9, 11, 21  # odd sizes: the middle pixel's ray runs through voxel column (4, 5)
STEP = 0.5
CAMERA_Z = 40.1  # the image plane: samples at z = CAMERA_Z - k * dt, none on a face of the grid
ALPHA = 0.05  # per voxel length, inside the band


def lit(colour: np.ndarray, cos: float) -> np.ndarray:
    """The straight colour of a lit sample with |n . l| = cos."""
    return np.minimum(colour * (AMBIENT + DIFFUSE * cos) + SPECULAR * cos**EXPONENT, 1.0)


@pytest.mark.parametrize("gradient, colour", [
    ((0.48, 0.36, 0.8), (0.2, 0.5, 0.9)),   # |n . l| = 0.8, no channel clamped
    ((0.28, 0.0, -0.96), (0.95, 0.5, 0.1)),  # |n . l| = 0.96 (facing away: two-sided), red clamped to 1
], ids=["oblique", "clamped"])
def test_shaded_pixel_of_a_linear_field_is_the_closed_form(gradient, colour):
    """A field f = a + g . x (g in world units) seen along -z, orthographic, through the middle
    pixel: opacity is ALPHA exactly for values in a band well inside the grid (a voxel away
    from the faces, where the gradient is one-sided) and 0 outside, the colour map one colour.
    n samples inside the band then give alpha 1 - (1 - a)^n with a = 1 - (1 - ALPHA)^step,
    and (straight) colour the lit colour of one sample."""
    g = np.asarray(gradient, dtype=np.float64)
    base = np.asarray(colour, dtype=np.float64)
    i = np.arange(GX)[None, None, :]
    j = np.arange(GY)[None, :, None]
    k = np.arange(GZ)[:, None, None]
    # Per voxel index the field changes by g times the spacing.
    field = 20.0 + g[0] * SX * i + g[1] * SY * j + g[2] * SZ * k
    tree = tspvol.build(field.astype(np.float32)[None], brick=8, spacing=(SX, SY, SZ), progress=False)

    dt = STEP * min(SX, SY, SZ)
    cx, cy = (GX - 1) / 2 * SX, (GY - 1) / 2 * SY
    value_at_z = lambda z: 20.0 + g[0] * cx + g[1] * cy + g[2] * z  # noqa: E731 (on the middle ray)
    # The band: the samples (z = CAMERA_Z - k dt) more than two voxels inside the grid (the
    # gradient is one-sided within one voxel of a face), its edges half a step beyond them.
    z = CAMERA_Z - np.arange(int(CAMERA_Z / dt) + 2) * dt
    band = z[(z > 2.0 * SZ) & (z < (GZ - 3) * SZ)]
    n = len(band)
    assert n > 20
    z_lo, z_hi = band.min() - dt / 2, band.max() + dt / 2
    v_lo, v_hi = sorted((value_at_z(z_lo), value_at_z(z_hi)))
    eps = 0.25 * abs(g[2]) * dt  # the ramps end a quarter of a step from the band's edge: no sample falls in them
    opacity = [(v_lo - eps, 0.0), (v_lo, ALPHA), (v_hi, ALPHA), (v_hi + eps, 0.0)]
    tf = tspvol.TransferFunction(np.stack([base, base]), opacity, range=(v_lo - 1.0, v_hi + 1.0))
    camera = tspvol.Camera((cx, cy, CAMERA_Z), (cx, cy, 0.0), (0.0, 1.0, 0.0), height=3.0)
    r = tspvol.Renderer(tree, tspvol.RenderSettings(5, 5, camera=camera, transfer_function=tf, step=STEP,
                                                    shading=True))

    cos = abs(g[2]) / np.linalg.norm(g)  # the view (and light) direction is -z
    a = 1.0 - (1.0 - ALPHA) ** STEP  # the step in voxel lengths, the opacity's unit one voxel length
    want = np.append(lit(base, cos), 1.0 - (1.0 - a) ** n)
    for frame in (r.render(0, 0.0, 0.0), r.render_reference(0)):
        assert frame.stats["items_mean"] == 0
        np.testing.assert_allclose(frame.image[2, 2], want, atol=1e-5, rtol=0)
    if colour[0] > 0.9:
        assert lit(base, cos)[0] == 1.0  # the clamp is what the second case tests


def test_step_and_opacity_count_in_voxel_lengths():
    """DESIGN.md, Units: the step is in voxel lengths l = min(spacing), dt = step * l, and alpha
    is per l: on a grid with l = 0.5 (not 1) a ray through the whole box at step 0.5 takes
    samples dt = 0.25 apart and composites n of them at 1 - (1 - ALPHA)^0.5 each. Unshaded,
    constant opacity: the colour is the colour map's, unlit."""
    sx, sy, sz = 0.5, 1.25, 0.75
    field = np.linspace(0.0, 1.0, GX * GY * GZ, dtype=np.float32).reshape(GZ, GY, GX)
    tree = tspvol.build(field[None], brick=8, spacing=(sx, sy, sz), progress=False)
    base = np.array([0.2, 0.5, 0.9])
    tf = tspvol.TransferFunction(np.stack([base, base]), [(0.0, ALPHA), (1.0, ALPHA)], range=(0.0, 1.0))
    cx, cy = (GX - 1) / 2 * sx, (GY - 1) / 2 * sy
    camera = tspvol.Camera((cx, cy, CAMERA_Z), (cx, cy, 0.0), (0.0, 1.0, 0.0), height=2.0)
    r = tspvol.Renderer(tree, tspvol.RenderSettings(5, 5, camera=camera, transfer_function=tf, step=STEP))
    dt = STEP * min(sx, sy, sz)
    z = CAMERA_Z - np.arange(int(CAMERA_Z / dt) + 2) * dt
    n = int(((z >= 0.0) & (z <= (GZ - 1) * sz)).sum())  # the closed box; no sample on a face
    a = 1.0 - (1.0 - ALPHA) ** STEP
    want = np.append(base, 1.0 - (1.0 - a) ** n)
    for frame in (r.render(0), r.render_reference(0)):
        assert frame.stats["samples"] == 25 * n  # every ray of the 5 x 5 image crosses the whole box
        np.testing.assert_allclose(frame.image[2, 2], want, atol=1e-5, rtol=0)
