//! Macrocells: the value range of every block of `SIDE`^3 cells of a brick, over the voxels that
//! the trilinear samples taken in those cells read, so that a ray march can jump over runs of
//! samples that the transfer function maps to zero without interpolating them (VTK's
//! fixed-point ray caster does the same with its 4^3 min-max blocks).
//!
//! A sample at position p lies in cell floor(p) and reads the voxels floor(p) and floor(p) + 1
//! on each axis. Macrocell m of a brick whose own voxels start at `lo` holds the cells
//! `[lo + SIDE m, lo + SIDE (m + 1))` (clipped to the brick's own range), so its samples read
//! the voxels `lo + SIDE m ..= lo + SIDE (m + 1)` (clipped to one past the own range: a ghost
//! voxel or the next brick's first): `SIDE + 1` per axis, ghosts included. The range is over the
//! finite voxels only: a sample whose stencil reads a missing (NaN) voxel is NaN, which the
//! march treats as transparent whatever the transfer function, so a macrocell is transparent
//! when its finite values are, and a macrocell with no finite voxel is transparent outright.

use super::{Brick, GHOST_HI, GHOST_LO};

/// Cells per macrocell side.
pub const SIDE: usize = 4;

/// The value ranges of one brick's macrocells.
#[derive(Clone, Debug, PartialEq)]
pub struct Macrocells {
    /// Macrocells per axis: the brick's own extent over `SIDE`, rounded up.
    pub dims: [usize; 3],
    /// Global index of the first own voxel of the brick (the first cell of macrocell 0).
    pub origin: [i32; 3],
    /// `[min, max]` of macrocell `(i, j, k)` at `(k * dims[1] + j) * dims[0] + i`; `[+inf, -inf]`
    /// where none of its voxels is finite.
    pub ranges: Vec<[f32; 2]>,
}

impl Macrocells {
    /// The macrocells of a padded brick (`GHOST_LO` ghost voxels below its own range,
    /// `GHOST_HI` above).
    pub fn new(brick: &Brick) -> Macrocells {
        let own: [usize; 3] = std::array::from_fn(|a| brick.dims[a] - GHOST_LO - GHOST_HI);
        let dims: [usize; 3] = own.map(|n| n.div_ceil(SIDE));
        let [px, py, _] = brick.dims;
        let [nx, ny, nz] = dims;
        // The padded indices macrocell m reads along axis a: first..=last.
        let first = |m: usize| GHOST_LO + SIDE * m;
        let last = |a: usize, m: usize| GHOST_LO + (SIDE * (m + 1)).min(own[a]);
        // Separable, the longest runs first: the ranges over z of whole planes (runs of
        // px * py voxels, which vectorise), then over y of rows, then over x.
        let plane = px * py;
        let (mut lo_z, mut hi_z) = (vec![f32::INFINITY; nz * plane], vec![f32::NEG_INFINITY; nz * plane]);
        for k in 0..nz {
            let (lo, hi) = (&mut lo_z[k * plane..][..plane], &mut hi_z[k * plane..][..plane]);
            for z in first(k)..=last(2, k) {
                let voxels = &brick.data[z * plane..][..plane];
                // f32::min and max pass over a NaN: the ranges are over the finite voxels.
                for ((l, h), &v) in lo.iter_mut().zip(hi.iter_mut()).zip(voxels) {
                    *l = l.min(v);
                    *h = h.max(v);
                }
            }
        }
        let (mut lo_y, mut hi_y) = (vec![f32::INFINITY; nz * ny * px], vec![f32::NEG_INFINITY; nz * ny * px]);
        for k in 0..nz {
            for j in 0..ny {
                let at = (k * ny + j) * px;
                let (lo, hi) = (&mut lo_y[at..][..px], &mut hi_y[at..][..px]);
                for y in first(j)..=last(1, j) {
                    let from = k * plane + y * px;
                    for ((l, h), (&a, &b)) in
                        lo.iter_mut().zip(hi.iter_mut()).zip(lo_z[from..][..px].iter().zip(&hi_z[from..][..px]))
                    {
                        *l = l.min(a);
                        *h = h.max(b);
                    }
                }
            }
        }
        let mut ranges = Vec::with_capacity(nz * ny * nx);
        for row in 0..nz * ny {
            let (lo, hi) = (&lo_y[row * px..][..px], &hi_y[row * px..][..px]);
            for i in 0..nx {
                let (a, b) = (first(i), last(0, i));
                ranges.push([
                    lo[a..=b].iter().fold(f32::INFINITY, |m, &v| m.min(v)),
                    hi[a..=b].iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)),
                ]);
            }
        }
        let origin = std::array::from_fn(|a| brick.base[a] + GHOST_LO as i32);
        Macrocells { dims, origin, ranges }
    }

    pub fn len(&self) -> usize {
        self.ranges.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    pub fn bytes(&self) -> usize {
        self.ranges.len() * std::mem::size_of::<[f32; 2]>() + std::mem::size_of::<Self>()
    }

    /// Chebyshev distances, in macrocells, from every macrocell to the nearest one that
    /// `visible` says is not transparent (capped at the brick's largest extent in macrocells,
    /// and at `u8::MAX`): 0 for a visible macrocell, and d >= 1 where every macrocell within
    /// d - 1 of it (on every axis) is transparent. Beyond the brick counts as transparent: a
    /// ray's samples in the brick end at its faces.
    pub fn distances(&self, visible: impl Fn([f32; 2]) -> bool) -> Vec<u8> {
        let [nx, ny, nz] = self.dims;
        let far = nx.max(ny).max(nz).min(u8::MAX as usize) as u8;
        let mut d: Vec<u8> = self.ranges.iter().map(|&r| if visible(r) { 0 } else { far }).collect();
        // The L-infinity distance transform is separable: along each axis in turn,
        // d(x) = min over x' of max(|x - x'|, d(x')), searched outwards from x until the
        // distance alone is no better.
        let mut line = [0u8; 256];
        let mut pass = |d: &mut [u8], n: usize, stride: usize, starts: &mut dyn Iterator<Item = usize>| {
            for start in starts {
                for i in 0..n {
                    line[i] = d[start + i * stride];
                }
                for i in 0..n {
                    let mut best = line[i];
                    let mut r = 1;
                    while r < best as usize {
                        let near = |j: Option<usize>| j.filter(|&j| j < n).map_or(far, |j| line[j]);
                        let v = near(i.checked_sub(r)).min(near(Some(i + r)));
                        best = best.min(v.max(r as u8));
                        r += 1;
                    }
                    d[start + i * stride] = best;
                }
            }
        };
        pass(&mut d, nx, 1, &mut (0..ny * nz).map(|r| r * nx));
        pass(&mut d, ny, nx, &mut (0..nz).flat_map(|k| (0..nx).map(move |i| k * nx * ny + i)));
        pass(&mut d, nz, nx * ny, &mut (0..nx * ny));
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brick::LeafBox;

    fn brick(lo: [usize; 3], hi: [usize; 3], f: impl Fn([i64; 3]) -> f32) -> Brick {
        let (base, dims) = LeafBox { lo, hi }.padded();
        let mut data = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    data.push(f([base[0] + i as i64, base[1] + j as i64, base[2] + k as i64]));
                }
            }
        }
        Brick { data, base: base.map(|b| b as i32), dims }
    }

    /// Against the definition, voxel by voxel, on a brick whose own extent is not a multiple
    /// of the side, with NaN voxels and a macrocell of nothing but NaN.
    #[test]
    fn ranges_are_over_the_finite_voxels_the_cells_samples_read() {
        let (lo, hi) = ([8usize, 16, 0], [19usize, 25, 6]);
        let missing = |p: [i64; 3]| p[0] == 12 && p[1] == 20 || p[0] <= 12 && p[1] <= 20 && p[2] <= 4;
        let value = |p: [i64; 3]| if missing(p) { f32::NAN } else { ((p[0] * 7 + p[1] * 13 + p[2] * 29) % 17) as f32 };
        let b = brick(lo, hi, value);
        let cells = Macrocells::new(&b);
        assert_eq!(cells.dims, [3, 3, 2]);
        assert_eq!(cells.origin, [8, 16, 0]);
        for k in 0..2 {
            for j in 0..3 {
                for i in 0..3 {
                    let m = [i, j, k];
                    let mut want = [f32::INFINITY, f32::NEG_INFINITY];
                    // Cells c of the macrocell inside the own box; their samples read c and c + 1.
                    for z in lo[2] + 4 * k..=(lo[2] + 4 * k + 4).min(hi[2]) {
                        for y in lo[1] + 4 * j..=(lo[1] + 4 * j + 4).min(hi[1]) {
                            for x in lo[0] + 4 * i..=(lo[0] + 4 * i + 4).min(hi[0]) {
                                let v = value([x as i64, y as i64, z as i64]);
                                if v.is_finite() {
                                    want = [want[0].min(v), want[1].max(v)];
                                }
                            }
                        }
                    }
                    assert_eq!(cells.ranges[(k * 3 + j) * 3 + i], want, "macrocell {m:?}");
                }
            }
        }
        assert_eq!(cells.ranges[0], [f32::INFINITY, f32::NEG_INFINITY], "all missing");
    }

    #[test]
    fn distances_are_chebyshev_distances_to_the_nearest_visible_macrocell() {
        let b = brick([0; 3], [32, 24, 20], |p| if p == [13, 9, 17] { 5.0 } else { 1.0 });
        let cells = Macrocells::new(&b);
        assert_eq!(cells.dims, [8, 6, 5]);
        let d = cells.distances(|[_, hi]| hi > 2.0);
        // Voxel (13, 9, 17) is read by the samples of macrocell x 3 (cells 12..16 read voxels
        // 12..=16), y 2 (voxels 8..=12) and z 4 (voxels 16..=20) only.
        let visible = [3usize, 2, 4];
        for k in 0..5 {
            for j in 0..6 {
                for i in 0..8 {
                    let want =
                        [i, j, k].iter().zip(visible).map(|(&a, v): (&usize, usize)| a.abs_diff(v)).max().unwrap();
                    assert_eq!(d[(k * 6 + j) * 8 + i] as usize, want, "macrocell {:?}", [i, j, k]);
                }
            }
        }
        // Nothing visible: every distance is the cap, the brick's largest extent.
        assert!(cells.distances(|_| false).iter().all(|&v| v == 8));
    }
}
