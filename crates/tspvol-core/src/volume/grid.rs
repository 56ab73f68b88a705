//! The geometry of a regular grid: voxel (i, j, k) sits at `origin + (i, j, k) * spacing`, and
//! the grid's box runs from the first to the last voxel centre, `[0, n - 1]` per axis in voxel
//! units. Axes are always listed x, y, z here (x fastest in memory).

use crate::error::{Error, Result};

/// The smallest voxel spacing, and the largest world coordinate or extent, a grid may have.
pub const MIN_SPACING: f64 = 1e-30;
pub const MAX_EXTENT: f64 = 1e30;
/// The most voxels a grid may have (a 32768^3 grid), so that voxel and byte counts of a step
/// never overflow; a tree's own limit (`tsp::octree::MAX_LEAVES`) is reached before it with
/// bricks smaller than 128.
pub const MAX_VOXELS: usize = 1 << 45;

#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// Voxels per axis, `[nx, ny, nz]`.
    pub dims: [usize; 3],
    /// World size of one voxel step per axis.
    pub spacing: [f64; 3],
    /// World position of voxel (0, 0, 0).
    pub origin: [f64; 3],
}

impl Grid {
    pub fn new(dims: [usize; 3], spacing: [f64; 3], origin: [f64; 3]) -> Result<Grid> {
        if dims.contains(&0) {
            return Err(Error::Shape(format!(
                "the grid has an empty axis: (nz, ny, nx) = ({}, {}, {})",
                dims[2], dims[1], dims[0]
            )));
        }
        if dims.iter().any(|&n| n > i32::MAX as usize / 4) {
            return Err(Error::Shape("the grid is too large along one axis".into()));
        }
        if dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d)).map_or(true, |n| n > MAX_VOXELS) {
            return Err(Error::Shape(format!(
                "the grid (nz, ny, nx) = ({}, {}, {}) has more than {MAX_VOXELS} voxels",
                dims[2], dims[1], dims[0]
            )));
        }
        // Bounded so that every world length the camera and the ray set-up compute (squared
        // diagonals included) is a finite, normal f64.
        if spacing.iter().any(|s| !(s.is_finite() && (MIN_SPACING..=MAX_EXTENT).contains(s))) {
            return Err(Error::parameter(
                "spacing",
                format!("must be finite, from {MIN_SPACING:e} to {MAX_EXTENT:e}, got {spacing:?}"),
            ));
        }
        if origin.iter().any(|o| !(o.is_finite() && o.abs() <= MAX_EXTENT)) {
            return Err(Error::parameter("origin", format!("must be finite, within +-{MAX_EXTENT:e}, got {origin:?}")));
        }
        if (0..3).any(|a| (dims[a] - 1) as f64 * spacing[a] > MAX_EXTENT) {
            return Err(Error::parameter(
                "spacing",
                format!("the grid would span more than {MAX_EXTENT:e} world units: spacing {spacing:?}"),
            ));
        }
        Ok(Grid { dims, spacing, origin })
    }

    /// The voxel length l: the smallest spacing. Sample steps are given in voxel lengths, and a
    /// transfer function's opacity is per voxel length unless it says otherwise.
    pub fn voxel_length(&self) -> f64 {
        self.spacing.iter().copied().fold(f64::INFINITY, f64::min)
    }

    pub fn voxels(&self) -> usize {
        self.dims.iter().product()
    }

    /// World corners of the grid's box (first and last voxel centres).
    pub fn world_box(&self) -> ([f64; 3], [f64; 3]) {
        let hi = std::array::from_fn(|a| self.origin[a] + (self.dims[a] - 1) as f64 * self.spacing[a]);
        (self.origin, hi)
    }

    pub fn world_from_voxel(&self, p: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|a| self.origin[a] + p[a] * self.spacing[a])
    }

    pub fn center(&self) -> [f64; 3] {
        let (lo, hi) = self.world_box();
        std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]))
    }

    /// Length of the box's diagonal in world units (at least one voxel step, so that a flat grid
    /// can still be framed).
    pub fn diagonal(&self) -> f64 {
        let (lo, hi) = self.world_box();
        let d = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
        d.max(self.spacing.iter().cloned().fold(0.0, f64::max))
    }
}
