//! Trilinear sampling of a block of voxels addressed by *global* voxel coordinates.
//!
//! Both the brick ray caster and the reference renderer sample through `VoxelBlock`: a brick is a
//! block whose `base` is its first (ghost) voxel, the reference renderer's block is the whole
//! padded grid. The cell index and the fractions are computed from the global position, so a
//! sample taken in a brick is bit-identical to the same sample taken in the whole grid.

#[derive(Clone, Copy)]
pub struct VoxelBlock<'a> {
    data: &'a [f32],
    /// Global voxel index of `data[0]`.
    base: [i32; 3],
    dims: [usize; 3],
}

impl<'a> VoxelBlock<'a> {
    pub fn new(data: &'a [f32], base: [i32; 3], dims: [usize; 3]) -> VoxelBlock<'a> {
        assert_eq!(data.len(), dims[0] * dims[1] * dims[2]);
        VoxelBlock { data, base, dims }
    }

    /// Global voxel index of the block's first voxel.
    pub fn base(&self) -> [i32; 3] {
        self.base
    }

    /// The voxels, x fastest, and the block's extent in voxels.
    pub fn data(&self) -> &'a [f32] {
        self.data
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// True when every voxel read by `value` and `gradient` around `p` is inside the block.
    #[cfg(test)]
    pub fn covers(&self, p: [f32; 3], with_gradient: bool) -> bool {
        let reach = if with_gradient { 1.0 } else { 0.0 };
        (0..3).all(|a| {
            let lo = (p[a] - reach).floor() as i64 - self.base[a] as i64;
            let hi = (p[a] + reach).floor() as i64 + 1 - self.base[a] as i64;
            lo >= 0 && hi < self.dims[a] as i64
        })
    }

    /// Trilinear interpolation at global voxel position `p`.
    #[inline(always)]
    pub fn value(&self, p: [f32; 3]) -> f32 {
        let (fx, fy, fz) = (floor(p[0]), floor(p[1]), floor(p[2]));
        let (tx, ty, tz) = (p[0] - fx as f32, p[1] - fy as f32, p[2] - fz as f32);
        let i = (fx - self.base[0]) as usize;
        let j = (fy - self.base[1]) as usize;
        let k = (fz - self.base[2]) as usize;
        let sy = self.dims[0];
        let sz = self.dims[0] * self.dims[1];
        let o = i + j * sy + k * sz;
        debug_assert!(o + 1 + sy + sz < self.data.len(), "sample outside its block at {p:?}");
        // SAFETY: the ray caster only samples positions inside the block's owned box, and the
        // block carries one ghost voxel below and two above it (debug-asserted above).
        let v = |off: usize| unsafe { *self.data.get_unchecked(o + off) };
        // Weights rather than nested lerps: the products are independent of each other, so the
        // dependency chain is three levels shorter.
        let (ux, uy, uz) = (1.0 - tx, 1.0 - ty, 1.0 - tz);
        let (w00, w10, w01, w11) = (uy * uz, ty * uz, uy * tz, ty * tz);
        // Along x in each of the four rows, then the rows weighted, in fused multiply-adds.
        let row = |off: usize| v(off + 1).mul_add(tx, v(off) * ux);
        row(sy).mul_add(w10, row(0) * w00) + row(sy + sz).mul_add(w11, row(sz) * w01)
    }

    /// `value` at four positions at once (`p[axis][lane]`), lane by lane the same arithmetic,
    /// laid out so that the compiler keeps the four lanes in one vector register.
    #[inline(always)]
    pub fn value4(&self, p: [[f32; 4]; 3]) -> [f32; 4] {
        debug_assert!(self.data.len() < 1 << 24, "value4 is for bricks, not whole grids");
        // Cell corners as floats: integers below 2^24 are exact, and float arithmetic stays in
        // vector registers where baseline x86-64 has no four-wide integer multiply.
        let f: [[f32; 4]; 3] = std::array::from_fn(|a| std::array::from_fn(|l| floor(p[a][l]) as f32));
        let t: [[f32; 4]; 3] = std::array::from_fn(|a| std::array::from_fn(|l| p[a][l] - f[a][l]));
        let u: [[f32; 4]; 3] = std::array::from_fn(|a| std::array::from_fn(|l| 1.0 - t[a][l]));
        let sy = self.dims[0];
        let sz = self.dims[0] * self.dims[1];
        let base = self.base.map(|b| b as f32);
        let (syf, szf) = (sy as f32, sz as f32);
        let o: [usize; 4] = std::array::from_fn(|l| {
            let o = (f[0][l] - base[0]) + (f[1][l] - base[1]) * syf + (f[2][l] - base[2]) * szf;
            // SAFETY: o is a whole number in [0, block voxels) and blocks have under 2^24 voxels.
            unsafe { o.to_int_unchecked::<i32>() as usize }
        });
        debug_assert!(o.iter().all(|&o| o + 1 + sy + sz < self.data.len()), "sample outside its block at {p:?}");
        // SAFETY: as in `value`; every lane's position lies in the block's owned box.
        let v = |off: usize| unsafe { *self.data.get_unchecked(off) };
        let w = |a: [f32; 4], b: [f32; 4]| -> [f32; 4] { std::array::from_fn(|l| a[l] * b[l]) };
        let (w00, w10, w01, w11) = (w(u[1], u[2]), w(t[1], u[2]), w(u[1], t[2]), w(t[1], t[2]));
        let row = |off: usize| -> [f32; 4] {
            std::array::from_fn(|l| v(o[l] + off + 1).mul_add(t[0][l], v(o[l] + off) * u[0][l]))
        };
        let (r0, r1, r2, r3) = (row(0), row(sy), row(sz), row(sy + sz));
        std::array::from_fn(|l| r1[l].mul_add(w10[l], r0[l] * w00[l]) + r3[l].mul_add(w11[l], r2[l] * w01[l]))
    }

    /// Central-difference gradient of the interpolated field, one voxel either side, in units of
    /// value per voxel step: g_x = (f(p + e_x) - f(p - e_x)) / 2, and so on.
    ///
    /// f(p + e_x) and f(p - e_x) share p's cell in y and z, so each axis needs the four
    /// bilinear interpolations across it at offsets -1..=2 from p's cell, one lerp each way:
    /// 16 voxels an axis, from one cell index and one set of fractions.
    #[inline(always)]
    pub fn gradient(&self, p: [f32; 3]) -> [f32; 3] {
        let (fx, fy, fz) = (floor(p[0]), floor(p[1]), floor(p[2]));
        let t = [p[0] - fx as f32, p[1] - fy as f32, p[2] - fz as f32];
        let i = (fx - self.base[0]) as usize;
        let j = (fy - self.base[1]) as usize;
        let k = (fz - self.base[2]) as usize;
        let stride = [1, self.dims[0], self.dims[0] * self.dims[1]];
        let o = i + j * stride[1] + k * stride[2];
        debug_assert!(o >= stride[0] + stride[1] + stride[2]);
        debug_assert!(o + 2 * (stride[0] + stride[1] + stride[2]) < self.data.len());
        // SAFETY: the block carries one ghost voxel below the owned box and two above it
        // (debug-asserted above), which is all that offsets -1..=2 reach.
        let v = |off: usize| unsafe { *self.data.get_unchecked(off) };
        let mut g = [0.0f32; 3];
        for axis in 0..3 {
            let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
            let (sa, sb, s) = (stride[a], stride[b], stride[axis]);
            let (ta, tb) = (t[a], t[b]);
            let plane = |base: usize| {
                let c0 = lerp(v(base), v(base + sa), ta);
                let c1 = lerp(v(base + sb), v(base + sb + sa), ta);
                lerp(c0, c1, tb)
            };
            let below = plane(o - s);
            let at = plane(o);
            let above = plane(o + s);
            let beyond = plane(o + 2 * s);
            g[axis] = 0.5 * (lerp(above, beyond, t[axis]) - lerp(below, at, t[axis]));
        }
        g
    }
}

/// `x.floor() as i32` for the non-negative positions the ray caster samples (every owned box
/// starts at voxel 0 or later): truncation, without the libm call that `floor` becomes on
/// baseline x86-64 and without the checks of a saturating `as` conversion.
#[inline(always)]
fn floor(x: f32) -> i32 {
    debug_assert!(x >= 0.0 && x < (1 << 30) as f32, "position {x} outside the grid");
    // SAFETY: sample positions lie inside a grid of at most i32::MAX / 4 voxels per axis.
    unsafe { x.to_int_unchecked() }
}

#[inline(always)]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + t * (b - a)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear field is reproduced exactly by trilinear interpolation, and its gradient is the
    /// field's slope.
    #[test]
    fn linear_field_is_exact() {
        let dims = [6, 5, 4];
        let base = [-1, -1, -1];
        let f = |x: f32, y: f32, z: f32| 0.5 * x - 0.25 * y + 2.0 * z + 1.0;
        let mut data = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    data.push(f((i as i32 + base[0]) as f32, (j as i32 + base[1]) as f32, (k as i32 + base[2]) as f32));
                }
            }
        }
        let b = VoxelBlock::new(&data, base, dims);
        for p in [[0.0, 0.0, 0.0], [1.25, 0.5, 0.75], [2.9, 1.1, 0.3]] {
            assert!(b.covers(p, true));
            assert!((b.value(p) - f(p[0], p[1], p[2])).abs() < 1e-5);
            let g = b.gradient(p);
            assert!((g[0] - 0.5).abs() < 1e-5 && (g[1] + 0.25).abs() < 1e-5 && (g[2] - 2.0).abs() < 1e-5);
        }
    }
}
