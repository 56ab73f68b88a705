//! Leaf bricks: the voxels of one octree leaf at one step plus the ghost voxels that sampling
//! next to its faces reads. This module holds the brick itself, where each leaf's brick sits in
//! the grid (`Layout`), the contracts of what gives bricks (`BrickSource`) and what takes them
//! (`BrickSink`), the sources that stand on memory (`MemoryBricks`, `StepBricks`), and the
//! byte-budgeted cache that bricks and partial images share. It knows nothing of the tree: the
//! octree makes the layout (`tsp::Octree::layout`).

pub mod cache;
pub mod macrocell;
pub mod memory;

pub use memory::{MemoryBricks, StepBricks};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::volume::series::read_clamped;
use crate::volume::{Grid, StepSource, VoxelBlock};

/// Ghost voxels below a brick's own range: the gradient at a sample just above the low face
/// reads one voxel further down.
pub const GHOST_LO: usize = 1;
/// Ghost voxels above: trilinear interpolation reads one voxel past the cell, the gradient one
/// more.
pub const GHOST_HI: usize = 2;

/// The own voxels `[lo, hi)` of one leaf, per axis (x, y, z).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LeafBox {
    pub lo: [usize; 3],
    pub hi: [usize; 3],
}

impl LeafBox {
    /// Own voxels per axis.
    pub fn own_dims(&self) -> [usize; 3] {
        std::array::from_fn(|a| self.hi[a] - self.lo[a])
    }

    /// Global index of the padded brick's first (ghost) voxel, and the padded extent.
    pub fn padded(&self) -> ([i64; 3], [usize; 3]) {
        let base = std::array::from_fn(|a| self.lo[a] as i64 - GHOST_LO as i64);
        let dims = std::array::from_fn(|a| self.hi[a] - self.lo[a] + GHOST_LO + GHOST_HI);
        (base, dims)
    }
}

/// Where every leaf's brick sits: leaf `l` owns the voxels of `leaves[l]`, and its padded
/// brick starts `OWN_OFFSET` voxels before that box on every axis (brick element `[k][j][i]`
/// is voxel `(lo + i - OWN_OFFSET, ...)`; beyond the grid the ghosts repeat the edge voxel).
/// The leaves partition the grid. This is the one statement of the layout: the store's
/// chunks, Python's dask view and every brick source follow it.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Voxels per axis of the grid, `[nx, ny, nz]`.
    pub dims: [usize; 3],
    pub leaves: Vec<LeafBox>,
}

impl Layout {
    /// Offset of a leaf's first own voxel inside its padded brick, per axis.
    pub const OWN_OFFSET: [usize; 3] = [GHOST_LO; 3];

    pub fn len(&self) -> usize {
        self.leaves.len()
    }

    pub fn is_empty(&self) -> bool {
        self.leaves.is_empty()
    }

    /// The box of leaf `leaf`, or an error naming it.
    pub fn leaf(&self, leaf: usize) -> Result<&LeafBox> {
        self.leaves.get(leaf).ok_or_else(|| {
            Error::parameter("leaf", format!("{leaf} is out of range: the tree has leaves 0 to {}", self.len() - 1))
        })
    }

    /// Puts one step (`nz * ny * nx` values, x fastest) together from its leaves' padded
    /// bricks, `brick(leaf)`. Leaves that share a z range form a slab of whole rows of the
    /// step; slabs are filled in parallel.
    pub fn assemble(&self, brick: impl Fn(usize) -> Result<Brick> + Sync) -> Result<Vec<f32>> {
        let [nx, ny, nz] = self.dims;
        let plane = nx * ny;
        // A step may be larger than the memory at hand (a store can claim any grid that its
        // tables agree with): a typed error, not an abort.
        let mut out: Vec<f32> = Vec::new();
        out.try_reserve_exact(plane * nz).map_err(|_| {
            crate::Error::parameter(
                "step",
                format!(
                    "a step of {nx} x {ny} x {nz} voxels ({} MB) does not fit in memory",
                    plane * nz * 4 / 1_000_000
                ),
            )
        })?;
        out.resize(plane * nz, 0.0);
        let slabs = self.z_slabs();
        let mut parts = Vec::with_capacity(slabs.len());
        let mut rest = out.as_mut_slice();
        for (z0, z1, leaves) in &slabs {
            let (part, tail) = rest.split_at_mut((z1 - z0) * plane);
            parts.push((part, *z0, leaves));
            rest = tail;
        }
        parts.into_par_iter().try_for_each(|(part, z0, leaves)| {
            for &leaf in leaves {
                let b = &self.leaves[leaf];
                let padded = brick(leaf)?;
                let [px, py, _] = padded.dims;
                let [ox, oy, oz] = Self::OWN_OFFSET;
                let n = b.hi[0] - b.lo[0];
                for z in b.lo[2]..b.hi[2] {
                    for y in b.lo[1]..b.hi[1] {
                        let src = ((z - b.lo[2] + oz) * py + y - b.lo[1] + oy) * px + ox;
                        let dst = ((z - z0) * ny + y) * nx + b.lo[0];
                        part[dst..dst + n].copy_from_slice(&padded.data[src..src + n]);
                    }
                }
            }
            Ok(())
        })?;
        Ok(out)
    }

    /// The leaves grouped by their z range, in ascending z: `(z0, z1, leaves)`. Octree leaves
    /// lie on a lattice, so the groups partition `[0, nz)`; any other layout is one group.
    fn z_slabs(&self) -> Vec<(usize, usize, Vec<usize>)> {
        let mut slabs: Vec<(usize, usize, Vec<usize>)> = Vec::new();
        let mut by_z: Vec<usize> = (0..self.len()).collect();
        by_z.sort_by_key(|&l| (self.leaves[l].lo[2], self.leaves[l].hi[2]));
        for l in by_z {
            let b = &self.leaves[l];
            match slabs.last_mut() {
                Some((z0, z1, leaves)) if (*z0, *z1) == (b.lo[2], b.hi[2]) => leaves.push(l),
                _ => slabs.push((b.lo[2], b.hi[2], vec![l])),
            }
        }
        let nz = self.dims[2];
        let partition = slabs.first().is_some_and(|s| s.0 == 0)
            && slabs.last().is_some_and(|s| s.1 == nz)
            && slabs.windows(2).all(|w| w[0].1 == w[1].0);
        if partition {
            slabs
        } else {
            vec![(0, nz, (0..self.len()).collect())]
        }
    }
}

/// A padded block of one leaf at one step. Outside the grid the ghosts repeat the edge voxel.
#[derive(Clone, Debug)]
pub struct Brick {
    pub data: Vec<f32>,
    /// Global voxel index of `data[0]` (the first ghost voxel).
    pub base: [i32; 3],
    pub dims: [usize; 3],
}

impl Brick {
    /// The padded brick of the own voxels `leaf` at `step`, cut from a step source.
    pub fn cut<S: StepSource + ?Sized>(source: &S, step: usize, leaf: &LeafBox) -> Result<Brick> {
        let (base, dims) = leaf.padded();
        let mut data = vec![0.0; dims.iter().product()];
        source.read_clamped(step, base, dims, &mut data)?;
        Ok(Brick { data, base: base.map(|b| b as i32), dims })
    }

    /// One whole step (`nz * ny * nx` values, x fastest) padded like a brick, in one pass: the
    /// block the reference renderer marches.
    pub fn whole(grid: &Grid, values: &[f32]) -> Brick {
        let whole = LeafBox { lo: [0; 3], hi: grid.dims };
        let (base, dims) = whole.padded();
        let mut data = vec![0.0; dims.iter().product()];
        read_clamped(values, grid.dims, base, dims, &mut data);
        Brick { data, base: base.map(|b| b as i32), dims }
    }

    pub fn block(&self) -> VoxelBlock<'_> {
        VoxelBlock::new(&self.data, self.base, self.dims)
    }

    pub fn bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<f32>() + std::mem::size_of::<Self>()
    }
}

/// Where bricks come from: memory, or a store on disk. Leaves are named by their index among
/// the octree's leaves, as in the source's `layout`.
pub trait BrickSource: Send + Sync {
    fn grid(&self) -> &Grid;
    fn steps(&self) -> usize;
    fn layout(&self) -> &Layout;
    /// The padded brick of leaf `leaf` at `step`, and the bytes read to get it.
    fn brick(&self, leaf: usize, step: usize) -> Result<(Brick, usize)>;

    /// The voxels of `step`, unpadded: `nz * ny * nx` values, x fastest.
    fn step(&self, step: usize) -> Result<Vec<f32>> {
        self.layout().assemble(|leaf| self.brick(leaf, step).map(|(brick, _)| brick))
    }
}

/// Where a build puts the padded bricks it cuts: memory, or a store's chunks. `put` is called
/// from many threads at once, each (leaf, step) once.
pub trait BrickSink: Sync {
    fn put(&self, leaf: usize, step: usize, brick: Brick) -> Result<()>;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::MemorySeries;

    /// Leaves on a lattice of side `side` over `dims` (short ones at the far faces).
    pub(crate) fn layout(dims: [usize; 3], side: usize) -> Layout {
        let cuts = |n: usize| (0..n).step_by(side).map(move |lo| (lo, (lo + side).min(n)));
        let mut leaves = Vec::new();
        for (z0, z1) in cuts(dims[2]) {
            for (y0, y1) in cuts(dims[1]) {
                for (x0, x1) in cuts(dims[0]) {
                    leaves.push(LeafBox { lo: [x0, y0, z0], hi: [x1, y1, z1] });
                }
            }
        }
        Layout { dims, leaves }
    }

    fn series(dims: [usize; 3], steps: usize) -> MemorySeries {
        let n = dims.iter().product::<usize>() * steps;
        let grid = Grid::new(dims, [1.0, 0.5, 2.0], [0.0; 3]).unwrap();
        MemorySeries::new(grid, steps, (0..n).map(|i| (i * 37 % 101) as f32 - 50.0).collect()).unwrap()
    }

    #[test]
    fn a_step_assembled_from_bricks_is_the_step() {
        let dims = [9, 6, 7];
        let s = series(dims, 2);
        let lay = layout(dims, 4);
        assert!(lay.z_slabs().len() == 2);
        let bricks = StepBricks::new(&s, lay.clone()).unwrap();
        for t in 0..2 {
            let assembled = lay.assemble(|leaf| bricks.brick(leaf, t).map(|(b, _)| b)).unwrap();
            assert_eq!(assembled, s.step(t));
            assert_eq!(bricks.step(t).unwrap(), s.step(t));
        }
        // Leaves whose z ranges overlap without matching are assembled as one slab.
        let odd = Layout {
            dims,
            leaves: vec![
                LeafBox { lo: [0, 0, 0], hi: [5, 6, 7] },
                LeafBox { lo: [5, 0, 0], hi: [9, 6, 3] },
                LeafBox { lo: [5, 0, 3], hi: [9, 6, 7] },
            ],
        };
        assert_eq!(odd.z_slabs().len(), 1);
        assert_eq!(odd.assemble(|leaf| Brick::cut(&s, 1, &odd.leaves[leaf])).unwrap(), s.step(1));
    }

    #[test]
    fn a_brick_holds_its_own_voxels_at_the_documented_offset_and_clamped_ghosts() {
        let dims = [9, 6, 7];
        let s = series(dims, 1);
        let lay = layout(dims, 4);
        let [nx, ny, nz] = dims;
        for b in &lay.leaves {
            let brick = Brick::cut(&s, 0, b).unwrap();
            let (_, pdims) = b.padded();
            assert_eq!(brick.dims, pdims);
            for k in 0..pdims[2] {
                for j in 0..pdims[1] {
                    for i in 0..pdims[0] {
                        let at = |v: usize, lo: usize, o: usize, n: usize| {
                            (v as i64 + lo as i64 - o as i64).clamp(0, n as i64 - 1) as usize
                        };
                        let [ox, oy, oz] = Layout::OWN_OFFSET;
                        let (x, y, z) = (at(i, b.lo[0], ox, nx), at(j, b.lo[1], oy, ny), at(k, b.lo[2], oz, nz));
                        assert_eq!(brick.data[(k * pdims[1] + j) * pdims[0] + i], s.step(0)[(z * ny + y) * nx + x]);
                    }
                }
            }
        }
        let whole = Brick::whole(s.grid(), s.step(0));
        let cut = Brick::cut(&s, 0, &LeafBox { lo: [0; 3], hi: dims }).unwrap();
        assert_eq!((whole.data, whole.base, whole.dims), (cut.data, cut.base, cut.dims));
        assert!(lay.leaf(lay.len()).is_err());
    }
}
