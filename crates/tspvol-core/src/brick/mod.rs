//! Leaf bricks: the voxels of one octree leaf at one step plus the ghost voxels that sampling
//! next to its faces reads, and the byte-budgeted cache that bricks and partial images share.

pub mod cache;
pub mod store;

use crate::error::Result;
use crate::tsp::Octree;
use crate::volume::{Grid, MemorySeries, StepSource, VoxelBlock};

/// Ghost voxels below a brick's own range: the gradient at a sample just above the low face
/// reads one voxel further down.
pub const GHOST_LO: usize = 1;
/// Ghost voxels above: trilinear interpolation reads one voxel past the cell, the gradient one
/// more.
pub const GHOST_HI: usize = 2;

/// A padded block of one leaf at one step. Outside the grid the ghosts repeat the edge voxel.
#[derive(Debug)]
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

/// Where bricks come from: memory, or a store on disk. Leaves are named by their index among
/// the octree's leaves.
pub trait BrickSource: Send + Sync {
    fn grid(&self) -> &Grid;
    fn steps(&self) -> usize;
    /// The padded brick of leaf `leaf` (own voxels `[lo, hi)`) at `step`, and the bytes read to
    /// get it.
    fn brick(&self, leaf: usize, lo: [usize; 3], hi: [usize; 3], step: usize) -> Result<(Brick, usize)>;

    /// The whole grid at `step`, padded like a brick (for the reference renderer).
    fn whole_step(&self, octree: &Octree, step: usize) -> Result<Brick> {
        let grid = self.grid().clone();
        let [nx, ny, _] = grid.dims;
        let mut values = vec![0.0f32; grid.voxels()];
        for (leaf, &id) in octree.leaves.iter().enumerate() {
            let node = &octree.nodes[id as usize];
            let (brick, _) = self.brick(leaf, node.lo, node.hi, step)?;
            let g = GHOST_LO;
            for z in node.lo[2]..node.hi[2] {
                for y in node.lo[1]..node.hi[1] {
                    let src = ((z - node.lo[2] + g) * brick.dims[1] + y - node.lo[1] + g) * brick.dims[0] + g;
                    let dst = (z * ny + y) * nx + node.lo[0];
                    let n = node.hi[0] - node.lo[0];
                    values[dst..dst + n].copy_from_slice(&brick.data[src..src + n]);
                }
            }
        }
        let one = MemorySeries::new(grid.clone(), 1, values)?;
        Brick::read(&one, 0, [0; 3], grid.dims)
    }
}

/// Bricks cut from any step source on demand.
pub struct StepBricks(pub std::sync::Arc<dyn StepSource>);

impl BrickSource for StepBricks {
    fn grid(&self) -> &Grid {
        self.0.grid()
    }

    fn steps(&self) -> usize {
        self.0.steps()
    }

    fn brick(&self, _leaf: usize, lo: [usize; 3], hi: [usize; 3], step: usize) -> Result<(Brick, usize)> {
        let brick = Brick::read(self.0.as_ref(), step, lo, hi)?;
        let bytes = brick.data.len() * std::mem::size_of::<f32>();
        Ok((brick, bytes))
    }

    fn whole_step(&self, _octree: &Octree, step: usize) -> Result<Brick> {
        Brick::read(self.0.as_ref(), step, [0; 3], self.0.grid().dims)
    }
}
