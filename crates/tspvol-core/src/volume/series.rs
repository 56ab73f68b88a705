//! Sources of time steps. The build and the bricks read a series only through `StepSource`, one
//! box of one step at a time, so that an in-memory array, a memory map or a reader of files can
//! stand behind it.

use super::Grid;
use crate::error::{Error, Result, VoxelIndex};

pub trait StepSource: Send + Sync {
    fn grid(&self) -> &Grid;
    fn steps(&self) -> usize;
    /// Copies the voxels `[lo, lo + dims)` of `step` into `out` (x fastest). Indices outside the
    /// grid are clamped to its edge, which is how ghost voxels beyond the grid are defined.
    fn read_clamped(&self, step: usize, lo: [i64; 3], dims: [usize; 3], out: &mut [f32]) -> Result<()>;

    /// Minimum and maximum of one step's finite voxels, or the error naming its first infinite
    /// voxel.
    fn scan(&self, step: usize) -> Result<[f32; 2]> {
        let grid = self.grid();
        let mut data = vec![0.0; grid.voxels()];
        self.read_clamped(step, [0; 3], grid.dims, &mut data)?;
        scan_values(&data, step, grid.dims)
    }
}

/// Min and max of one step's finite voxels (NaN marks a missing voxel and is left out;
/// `[inf, -inf]` when every voxel is missing), refusing +-Inf with the first offending voxel.
pub fn scan_values(values: &[f32], step: usize, dims: [usize; 3]) -> Result<[f32; 2]> {
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    for (i, &v) in values.iter().enumerate() {
        if v.is_infinite() {
            let [nx, ny, _] = dims;
            let at = VoxelIndex { step, z: i / (nx * ny), y: (i / nx) % ny, x: i % nx };
            return Err(Error::NonFinite { value: v, at });
        }
        // f32::min and max ignore a NaN operand.
        lo = lo.min(v);
        hi = hi.max(v);
    }
    Ok([lo, hi])
}

/// A whole series held in memory as one `(T, nz, ny, nx)` float32 buffer.
pub struct MemorySeries {
    grid: Grid,
    steps: usize,
    data: Vec<f32>,
}

impl MemorySeries {
    pub fn new(grid: Grid, steps: usize, data: Vec<f32>) -> Result<MemorySeries> {
        if steps == 0 {
            return Err(Error::Shape("the series has no time steps (T = 0)".into()));
        }
        if data.len() != steps * grid.voxels() {
            return Err(Error::Shape(format!(
                "buffer of {} values does not match {} steps of {:?} voxels",
                data.len(),
                steps,
                grid.dims
            )));
        }
        Ok(MemorySeries { grid, steps, data })
    }

    pub fn step(&self, t: usize) -> &[f32] {
        let n = self.grid.voxels();
        &self.data[t * n..(t + 1) * n]
    }

    pub fn data(&self) -> &[f32] {
        &self.data
    }
}

impl StepSource for MemorySeries {
    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn steps(&self) -> usize {
        self.steps
    }

    fn read_clamped(&self, step: usize, lo: [i64; 3], dims: [usize; 3], out: &mut [f32]) -> Result<()> {
        read_clamped(self.step(step), self.grid.dims, lo, dims, out);
        Ok(())
    }

    fn scan(&self, step: usize) -> Result<[f32; 2]> {
        scan_values(self.step(step), step, self.grid.dims)
    }
}

/// Copies the voxels `[lo, lo + dims)` of one step's buffer (`grid` voxels, x fastest) into
/// `out`, clamping indices outside the grid to its edge.
pub fn read_clamped(src: &[f32], grid: [usize; 3], lo: [i64; 3], dims: [usize; 3], out: &mut [f32]) {
    debug_assert_eq!(out.len(), dims.iter().product::<usize>());
    let [nx, ny, nz] = grid;
    let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
    let mut o = 0;
    for k in 0..dims[2] {
        let z = clamp(lo[2] + k as i64, nz);
        for j in 0..dims[1] {
            let y = clamp(lo[1] + j as i64, ny);
            let row = &src[(z * ny + y) * nx..(z * ny + y + 1) * nx];
            // Interior run copied at once; clamped ends element by element.
            let x_first = lo[0];
            let dst = &mut out[o..o + dims[0]];
            let inner_lo = (0i64.max(-x_first)) as usize;
            let inner_hi = ((nx as i64 - x_first).clamp(0, dims[0] as i64)) as usize;
            if inner_lo < inner_hi {
                let s = (x_first + inner_lo as i64) as usize;
                dst[inner_lo..inner_hi].copy_from_slice(&row[s..s + inner_hi - inner_lo]);
            }
            for (i, d) in dst.iter_mut().enumerate() {
                if i < inner_lo || i >= inner_hi {
                    *d = row[clamp(x_first + i as i64, nx)];
                }
            }
            o += dims[0];
        }
    }
}

/// One step held in memory, borrowed: the source a store writer extracts bricks from.
pub struct StepView<'a> {
    pub grid: &'a Grid,
    pub step: usize,
    pub data: &'a [f32],
}

impl StepSource for StepView<'_> {
    fn grid(&self) -> &Grid {
        self.grid
    }

    fn steps(&self) -> usize {
        self.step + 1
    }

    fn read_clamped(&self, step: usize, lo: [i64; 3], dims: [usize; 3], out: &mut [f32]) -> Result<()> {
        debug_assert_eq!(step, self.step);
        read_clamped(self.data, self.grid.dims, lo, dims, out);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamped_read_replicates_the_edge() {
        let grid = Grid::new([3, 2, 1], [1.0; 3], [0.0; 3]).unwrap();
        let data: Vec<f32> = (0..6).map(|v| v as f32).collect();
        let s = MemorySeries::new(grid, 1, data).unwrap();
        let mut out = vec![0.0; 5];
        s.read_clamped(0, [-1, 1, 0], [5, 1, 1], &mut out).unwrap();
        assert_eq!(out, vec![3.0, 3.0, 4.0, 5.0, 5.0]);
        let mut out = vec![0.0; 2 * 3];
        s.read_clamped(0, [2, -1, 0], [2, 3, 1], &mut out).unwrap();
        assert_eq!(out, vec![2.0, 2.0, 2.0, 2.0, 5.0, 5.0]);
    }
}
