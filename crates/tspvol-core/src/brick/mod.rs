//! Leaf bricks: the voxels of one octree leaf at one step plus the ghost voxels that sampling
//! next to its faces reads, and the byte-budgeted cache that bricks and partial images share.

pub mod cache;

use crate::error::Result;
use crate::volume::{StepSource, VoxelBlock};

/// Ghost voxels below a brick's own range: the gradient at a sample just above the low face
/// reads one voxel further down.
pub const GHOST_LO: usize = 1;
/// Ghost voxels above: trilinear interpolation reads one voxel past the cell, the gradient one
/// more.
pub const GHOST_HI: usize = 2;

/// A padded block of one leaf at one step. Outside the grid the ghosts repeat the edge voxel.
pub struct Brick {
    pub data: Vec<f32>,
    /// Global voxel index of `data[0]` (the first ghost voxel).
    pub base: [i32; 3],
    pub dims: [usize; 3],
}

impl Brick {
    /// Padded extent of the voxels `[lo, hi)`.
    pub fn padded(lo: [usize; 3], hi: [usize; 3]) -> ([i64; 3], [usize; 3]) {
        let base = std::array::from_fn(|a| lo[a] as i64 - GHOST_LO as i64);
        let dims = std::array::from_fn(|a| hi[a] - lo[a] + GHOST_LO + GHOST_HI);
        (base, dims)
    }

    pub fn read(source: &dyn StepSource, step: usize, lo: [usize; 3], hi: [usize; 3]) -> Result<Brick> {
        let (base, dims) = Brick::padded(lo, hi);
        let mut data = vec![0.0; dims.iter().product()];
        source.read_clamped(step, base, dims, &mut data)?;
        Ok(Brick { data, base: base.map(|b| b as i32), dims })
    }

    pub fn block(&self) -> VoxelBlock<'_> {
        VoxelBlock::new(&self.data, self.base, self.dims)
    }

    pub fn bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<f32>() + std::mem::size_of::<Self>()
    }
}
