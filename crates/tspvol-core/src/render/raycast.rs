//! The ray caster: which global samples of a ray fall in a box, and the front-to-back march
//! over them.
//!
//! Sample k of a ray sits at `origin + dir * (k * dt)`, computed by `position` and nothing else,
//! in both the brick ray caster and the reference renderer. A box owns the half-open range
//! `[lo, hi)` per axis (closed at the grid's last voxel), tested on those positions, so every
//! sample inside the grid belongs to exactly one leaf brick. Each component of the position is
//! monotone in k, so the samples inside a box form one run of consecutive k.

use super::camera::Ray;
use super::transfer::{Classifier, Shading};
use crate::brick::macrocell::Macrocells;
use crate::volume::VoxelBlock;

#[inline(always)]
pub fn position(ray: &Ray, k: i32, dt: f32) -> [f32; 3] {
    let t = k as f32 * dt;
    [ray.dir[0].mul_add(t, ray.origin[0]), ray.dir[1].mul_add(t, ray.origin[1]), ray.dir[2].mul_add(t, ray.origin[2])]
}

/// The region of voxel space a node owns.
#[derive(Clone, Copy, Debug)]
pub struct OwnedBox {
    pub(super) lo: [f32; 3],
    pub(super) hi: [f32; 3],
    pub(super) hi_closed: [bool; 3],
}

impl OwnedBox {
    /// The box of voxels `[lo, hi)` in a grid of `dims` voxels.
    pub fn new(lo: [usize; 3], hi: [usize; 3], dims: [usize; 3]) -> OwnedBox {
        let closed: [bool; 3] = std::array::from_fn(|a| hi[a] == dims[a]);
        OwnedBox {
            lo: lo.map(|v| v as f32),
            hi: std::array::from_fn(|a| if closed[a] { (dims[a] - 1) as f32 } else { hi[a] as f32 }),
            hi_closed: closed,
        }
    }

    pub fn grid(dims: [usize; 3]) -> OwnedBox {
        OwnedBox::new([0; 3], dims, dims)
    }

    /// Two ulps of the largest coordinate of the box along axis `a` (and at least of 1): a
    /// bound on how far a rounded f32 sample position near the box is from the exact one.
    #[inline]
    pub(super) fn position_ulps(&self, a: usize) -> f32 {
        (self.lo[a].abs().max(self.hi[a].abs()) + 1.0) * (2.0 * f32::EPSILON)
    }

    /// Corners in voxel space, for footprints.
    pub fn corners(&self) -> ([f64; 3], [f64; 3]) {
        (self.lo.map(|v| v as f64), self.hi.map(|v| v as f64))
    }

    #[inline(always)]
    pub fn contains(&self, p: [f32; 3]) -> bool {
        (0..3).all(|a| p[a] >= self.lo[a] && if self.hi_closed[a] { p[a] <= self.hi[a] } else { p[a] < self.hi[a] })
    }

    /// The inclusive run `[k0, k1]` of sample indices (k >= 0) whose positions lie in the box.
    pub fn samples(&self, ray: &Ray, dt: f32) -> Option<(i32, i32)> {
        // Slab estimate in f64, then the exact decision on the f32 positions.
        let mut t0 = 0.0f64;
        let mut t1 = f64::INFINITY;
        for a in 0..3 {
            let (o, d) = (ray.origin[a] as f64, ray.dir[a] as f64);
            let (lo, hi) = (self.lo[a] as f64, self.hi[a] as f64);
            if d == 0.0 {
                if o < lo || o > hi {
                    return None;
                }
                continue;
            }
            let (mut ta, mut tb) = ((lo - o) / d, (hi - o) / d);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            // The positions are rounded to f32: near a face their error is up to an ulp of the
            // face's coordinate, which along a ray that grazes the face is a long way in t.
            let widen = self.position_ulps(a) as f64 / d.abs();
            t0 = t0.max(ta - widen);
            t1 = t1.min(tb + widen);
        }
        let dt64 = dt as f64;
        // Samples of slack for the slab's rounding; truncating conversions stand in for
        // floor and ceil (libm calls on baseline x86-64), since the walks below correct any
        // estimate that brackets the run.
        let slack = 1 + (t1.abs().max(t0.abs()) * 1e-5 / dt64) as i64;
        if t0 > t1 + slack as f64 * dt64 {
            return None;
        }
        let limit = (i32::MAX / 2) as i64;
        let mut k0 = ((t0 / dt64) as i64 - slack).clamp(0, limit) as i32;
        let mut k1 = ((t1 / dt64) as i64 + 1 + slack).clamp(0, limit) as i32;
        while k0 <= k1 && !self.contains(position(ray, k0, dt)) {
            k0 += 1;
        }
        if k0 > k1 {
            return None;
        }
        while !self.contains(position(ray, k1, dt)) {
            k1 -= 1;
        }
        // The slab estimate is only an estimate; the run is extended to its true ends.
        while k0 > 0 && self.contains(position(ray, k0 - 1, dt)) {
            k0 -= 1;
        }
        while (k1 as i64) < limit && self.contains(position(ray, k1 + 1, dt)) {
            k1 += 1;
        }
        Some((k0, k1))
    }
}

impl OwnedBox {
    /// `samples` for eight rays, as `(k0, k1)` per lane with `(1, 0)` for no samples; eight
    /// lanes at once where the CPU has AVX2.
    #[inline]
    pub fn samples8(&self, rays: &[Ray; 8], dt: f32) -> ([i32; 8], [i32; 8]) {
        #[cfg(target_arch = "x86_64")]
        if super::simd::available() {
            // SAFETY: the CPU has AVX2.
            return unsafe { super::simd::samples8(self, rays, dt) };
        }
        let runs: [_; 8] = std::array::from_fn(|l| self.samples(&rays[l], dt).unwrap_or((1, 0)));
        (runs.map(|r| r.0), runs.map(|r| r.1))
    }
}

/// What a march needs besides the ray: data, classification, shading, when to stop, and where
/// it may jump over samples that cannot show.
pub struct March<'a> {
    pub block: VoxelBlock<'a>,
    pub classifier: &'a Classifier,
    pub shading: Option<&'a Shading>,
    /// 1 / spacing per axis, to turn voxel gradients into world gradients.
    pub inv_spacing: [f32; 3],
    pub dt: f32,
    /// Accumulated opacity at which the ray stops.
    pub termination: f32,
    /// The block's transparent macrocells, or None to interpolate every sample.
    pub skip: Option<Skip<'a>>,
    /// For maximum intensity projection: the block's macrocells, whose largest values bound
    /// what a sample in them can add to a ray's maximum (None: every sample is interpolated).
    pub ceilings: Option<&'a Macrocells>,
}

/// Samples a march took: `samples` interpolated and classified, `skipped` jumped over in
/// transparent macrocells. Their sum is what a march without skipping takes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Taken {
    pub samples: u64,
    pub skipped: u64,
}

impl std::ops::Add for Taken {
    type Output = Taken;
    fn add(self, o: Taken) -> Taken {
        Taken { samples: self.samples + o.samples, skipped: self.skipped + o.skipped }
    }
}

impl std::ops::AddAssign for Taken {
    fn add_assign(&mut self, o: Taken) {
        *self = *self + o;
    }
}

impl std::iter::Sum for Taken {
    fn sum<I: Iterator<Item = Taken>>(iter: I) -> Taken {
        iter.fold(Taken::default(), |a, b| a + b)
    }
}

/// The macrocells of a march's block as the march reads them (`brick::macrocell`): per
/// macrocell the Chebyshev distance, in macrocells, to the nearest one whose samples can show
/// (0 for those), so that a sample in a macrocell at distance d >= 1 is transparent and so is
/// every later sample of its ray until the ray leaves the cube of macrocells within d - 1.
///
/// Where the ray leaves that cube is computed from the sample's f32 position, less `slack`
/// (`SLACK + SLACK_PER_UNIT * (reach + t)` voxels, t the sample's ray parameter), which bounds
/// the rounding of both positions and of the bound itself: sample positions are within
/// 2^-23 (|p| + t) of the exact line, so the jump never passes a sample whose own position lies
/// outside the cube. The arithmetic is written once here and repeated operation for operation
/// by the eight-lane march, so both jump the same samples.
#[derive(Clone, Copy, Debug)]
pub struct Skip<'a> {
    pub distances: &'a [u8],
    pub dims: [usize; 3],
    /// Global index of the first cell of macrocell 0.
    pub origin: [i32; 3],
    /// `SLACK + SLACK_PER_UNIT * reach`, reach the largest coordinate the block's macrocells span.
    pub slack: f32,
}

/// Absolute part of the slack of a jump, voxels.
const SLACK: f32 = 1.0 / 1024.0;
/// Part of the slack per voxel of position and per unit of ray parameter: 8 times the rounding.
pub(super) const SLACK_PER_UNIT: f32 = 1.0 / (1u32 << 20) as f32;
/// The longest jump, in samples (bounds the conversion to an integer).
pub(super) const JUMP_CAP: f32 = (1u32 << 30) as f32;

impl<'a> Skip<'a> {
    /// `distances` as `Macrocells::distances` gives them for `cells`.
    pub fn new(cells: &crate::brick::macrocell::Macrocells, distances: &'a [u8]) -> Skip<'a> {
        assert_eq!(distances.len(), cells.len());
        let side = crate::brick::macrocell::SIDE as i32;
        let reach = (0..3)
            .map(|a| (cells.origin[a].abs() + side * (cells.dims[a] as i32 + u8::MAX as i32)) as f32)
            .fold(0.0f32, f32::max);
        Skip { distances, dims: cells.dims, origin: cells.origin, slack: SLACK + SLACK_PER_UNIT * reach }
    }

    /// The macrocell of a sample in cell `cell` and its distance.
    #[inline(always)]
    pub(super) fn lookup(&self, cell: [i32; 3]) -> ([i32; 3], u8) {
        let m: [i32; 3] = std::array::from_fn(|a| (cell[a] - self.origin[a]) >> 2);
        debug_assert!((0..3).all(|a| m[a] >= 0 && (m[a] as usize) < self.dims[a]), "cell {cell:?} outside the block");
        let i = (m[2] as usize * self.dims[1] + m[1] as usize) * self.dims[0] + m[0] as usize;
        // SAFETY: samples lie in the block's own box, whose cells are the macrocells'.
        (m, unsafe { *self.distances.get_unchecked(i) })
    }

    /// Samples from this one (at `p`, ray parameter `t`, in macrocell `m` at distance `d` >= 1)
    /// on that are transparent: this one and every one before the ray leaves the cube of
    /// macrocells within d - 1 of m, less the slack. `sign` is the sign of the ray's direction
    /// per axis (+1 for 0), `inv` 1 / |direction| per axis (`f32::MAX` for 0).
    #[inline(always)]
    pub(super) fn jump(
        &self,
        p: [f32; 3],
        t: f32,
        m: [i32; 3],
        d: u8,
        sign: [f32; 3],
        inv: [f32; 3],
        inv_dt: f32,
    ) -> i32 {
        let d = d as i32;
        let slack = t.mul_add(SLACK_PER_UNIT, self.slack);
        let side = crate::brick::macrocell::SIDE as i32;
        let gap = |a: usize| {
            // The cube's face ahead along axis a: cells below origin + side (m + d) going up,
            // from origin + side (m - d + 1) going down.
            let face = if sign[a] > 0.0 { m[a] + d } else { m[a] - d + 1 };
            let face = (self.origin[a] + side * face) as f32;
            ((face - p[a]) * sign[a] - slack) * inv[a]
        };
        let reach = gap(0).min(gap(1)).min(gap(2));
        1 + (reach * inv_dt).max(0.0).min(JUMP_CAP) as i32
    }
}

/// Per axis of a direction: its sign (+1 for 0) and 1 / |component| (`f32::MAX` for 0), as
/// `Skip::jump` takes them.
#[inline(always)]
pub(super) fn jump_axes(dir: [f32; 3]) -> ([f32; 3], [f32; 3]) {
    (dir.map(|v| if v < 0.0 { -1.0 } else { 1.0 }), dir.map(|v| if v == 0.0 { f32::MAX } else { 1.0 / v.abs() }))
}

impl March<'_> {
    /// Composites samples `k0..=k1` front to back into `acc` (premultiplied RGBA); returns the
    /// samples taken (interpolated, and jumped over in transparent macrocells).
    ///
    /// Interpolation, opacity, colour and compositing use fused multiply-adds (`mul_add`, one
    /// rounding, so the same bits on every CPU): compiled for the FMA instructions where the
    /// CPU has them, and the standard library's `fmaf` elsewhere.
    #[inline]
    pub fn run(&self, ray: &Ray, k0: i32, k1: i32, acc: &mut [f32; 4]) -> Taken {
        #[cfg(target_arch = "x86_64")]
        if is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has FMA.
            return unsafe { self.run_fused(ray, k0, k1, acc) };
        }
        self.march(ray, k0, k1, acc)
    }

    /// `march` compiled with FMA instructions.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "fma")]
    unsafe fn run_fused(&self, ray: &Ray, k0: i32, k1: i32, acc: &mut [f32; 4]) -> Taken {
        self.march(ray, k0, k1, acc)
    }

    #[inline(always)]
    fn march(&self, ray: &Ray, k0: i32, k1: i32, acc: &mut [f32; 4]) -> Taken {
        // Locals rather than fields: the loop then keeps everything in registers.
        let (block, classifier, dt, termination) = (self.block, self.classifier, self.dt, self.termination);
        let (sign, inv) = jump_axes(ray.dir);
        let inv_dt = 1.0 / dt;
        let mut c = *acc;
        let mut k = k0;
        let mut skipped = 0;
        while k <= k1 && c[3] < termination {
            let p = position(ray, k, dt);
            if let Some(skip) = &self.skip {
                let (m, d) = skip.lookup(p.map(floor));
                if d > 0 {
                    let n = skip.jump(p, k as f32 * dt, m, d, sign, inv, inv_dt).min(k1 + 1 - k);
                    skipped += n as u64;
                    k += n;
                    continue;
                }
            }
            k += 1;
            let Some(mut s) = classifier.classify(block.value(p)) else {
                continue;
            };
            if let Some(shading) = self.shading {
                let g = block.gradient(p);
                let g = [g[0] * self.inv_spacing[0], g[1] * self.inv_spacing[1], g[2] * self.inv_spacing[2]];
                s = shading.apply(s, g, ray.world_dir);
            }
            let w = 1.0 - c[3];
            c = std::array::from_fn(|i| w.mul_add(s[i], c[i]));
        }
        *acc = c;
        Taken { samples: (k - k0) as u64 - skipped, skipped }
    }
}

/// `floor` of a sample position's component: truncation, as `VoxelBlock::value` takes it.
#[inline(always)]
fn floor(x: f32) -> i32 {
    // SAFETY: sample positions are non-negative and inside the grid, far below i32::MAX.
    unsafe { x.to_int_unchecked() }
}

impl March<'_> {
    /// Maximum intensity projection: folds the values of samples `k0..=k1` into `max` (NaN
    /// samples, whose stencil reads a missing voxel, are left out); returns the samples taken.
    /// With `ceilings`, a sample in a macrocell whose largest value (widened by the
    /// interpolation's rounding) is not above the maximum so far cannot raise it and is
    /// skipped uninterpolated.
    #[inline]
    pub fn run_max(&self, ray: &Ray, k0: i32, k1: i32, max: &mut f32) -> Taken {
        let (block, dt) = (self.block, self.dt);
        let mut m = *max;
        let mut skipped = 0;
        for k in k0..=k1 {
            let p = position(ray, k, dt);
            if let Some(cells) = self.ceilings {
                if !(ceiling(cells, p.map(floor)) > m) {
                    skipped += 1;
                    continue;
                }
            }
            let v = block.value(p);
            // Written so that a NaN value is left out, and as the eight-lane march compares.
            if v > m {
                m = v;
            }
        }
        *max = m;
        let taken = (k1 - k0 + 1).max(0) as u64;
        Taken { samples: taken - skipped, skipped }
    }
}

/// Ceilings widen a macrocell's largest value by 2^-20 of its magnitude (and the smallest
/// normal), as `Classifier::transparent_samples` widens an interval: no interpolated value
/// of its voxels is above that.
pub(super) const CEILING_PAD: f32 = 1.0 / (1u32 << 20) as f32;

/// The widened largest value of the macrocell of a sample in cell `cell` (NaN, never above
/// anything, where the macrocell has no finite voxel: its samples are all NaN).
#[inline(always)]
pub(super) fn ceiling(cells: &Macrocells, cell: [i32; 3]) -> f32 {
    let m: [i32; 3] = std::array::from_fn(|a| (cell[a] - cells.origin[a]) >> 2);
    debug_assert!((0..3).all(|a| m[a] >= 0 && (m[a] as usize) < cells.dims[a]), "cell {cell:?} outside the block");
    let i = (m[2] as usize * cells.dims[1] + m[1] as usize) * cells.dims[0] + m[0] as usize;
    // SAFETY: samples lie in the block's own box, whose cells are the macrocells'.
    let hi = unsafe { cells.ranges.get_unchecked(i)[1] };
    hi + hi.abs() * CEILING_PAD + f32::MIN_POSITIVE
}

impl March<'_> {
    /// `run_max` for eight rays (`max[l]` the maximum so far of lane l), eight lanes at once
    /// where the CPU has AVX2: the same maxima bit for bit and the same counts.
    #[inline]
    pub fn run_max8(&self, rays: &[Ray; 8], k0: [i32; 8], k1: [i32; 8], max: &mut [f32; 8]) -> Taken {
        #[cfg(target_arch = "x86_64")]
        if super::simd::available() {
            // SAFETY: the CPU has AVX2, and the runs are `OwnedBox::samples` of this block's box.
            return unsafe { super::simd::max8(self, rays, k0, k1, max) };
        }
        (0..8).map(|l| self.run_max(&rays[l], k0[l], k1[l], &mut max[l])).sum()
    }
}

impl March<'_> {
    /// Four rays at once: `run` for each lane (the same arithmetic, so the same pixels and
    /// sample counts), with positions and interpolation four wide. A lane whose run
    /// `k0[l]..=k1[l]` is empty (k0 > k1) takes no samples.
    #[inline]
    pub fn run4(&self, rays: &[Ray; 4], k0: [i32; 4], k1: [i32; 4], acc: &mut [[f32; 4]; 4]) -> Taken {
        if self.skip.is_some() {
            // Lanes that jump apart are marched one at a time.
            return (0..4).filter(|&l| k0[l] <= k1[l]).map(|l| self.run(&rays[l], k0[l], k1[l], &mut acc[l])).sum();
        }
        let (block, classifier, dt, termination) = (self.block, self.classifier, self.dt, self.termination);
        let lanes = 0..4usize;
        let first = lanes.clone().filter(|&l| k0[l] <= k1[l]).map(|l| k0[l]).min();
        let Some(first) = first else { return Taken::default() };
        let last = lanes.clone().filter(|&l| k0[l] <= k1[l]).map(|l| k1[l]).max().expect("a lane is not empty");
        let origin: [[f32; 4]; 3] = std::array::from_fn(|a| std::array::from_fn(|l| rays[l].origin[a]));
        let dir: [[f32; 4]; 3] = std::array::from_fn(|a| std::array::from_fn(|l| rays[l].dir[a]));
        // Idle lanes sample a position known to be inside the block (its first own voxel), so
        // that all four loads stay in bounds; their results are discarded.
        let safe: [f32; 3] = std::array::from_fn(|a| (block.base()[a] + 1) as f32);
        let mut c = *acc;
        let mut taken = 0u64;
        for k in first..=last {
            let active: [bool; 4] = std::array::from_fn(|l| k >= k0[l] && k <= k1[l] && c[l][3] < termination);
            if !active.iter().any(|&a| a) {
                if lanes.clone().all(|l| k > k1[l] || c[l][3] >= termination || k0[l] > k1[l]) {
                    break;
                }
                continue;
            }
            let t = k as f32 * dt;
            let p: [[f32; 4]; 3] = std::array::from_fn(|a| {
                std::array::from_fn(|l| if active[l] { dir[a][l].mul_add(t, origin[a][l]) } else { safe[a] })
            });
            let v = block.value4(p);
            for l in 0..4 {
                if !active[l] {
                    continue;
                }
                taken += 1;
                let Some(mut s) = classifier.classify(v[l]) else {
                    continue;
                };
                if let Some(shading) = self.shading {
                    let g = block.gradient([p[0][l], p[1][l], p[2][l]]);
                    let g = [g[0] * self.inv_spacing[0], g[1] * self.inv_spacing[1], g[2] * self.inv_spacing[2]];
                    s = shading.apply(s, g, rays[l].world_dir);
                }
                let w = 1.0 - c[l][3];
                c[l] = std::array::from_fn(|i| w.mul_add(s[i], c[l][i]));
            }
        }
        *acc = c;
        Taken { samples: taken, skipped: 0 }
    }
}

impl March<'_> {
    /// Eight rays at once: the AVX2 march where the CPU has it, else `run4` on each half. The
    /// same pixels and sample counts as `run` either way.
    #[inline]
    pub fn run8(&self, rays: &[Ray; 8], k0: [i32; 8], k1: [i32; 8], acc: &mut [[f32; 4]; 8]) -> Taken {
        #[cfg(target_arch = "x86_64")]
        if super::simd::available() {
            // SAFETY: the CPU has AVX2, and the runs are `OwnedBox::samples` of this block's box.
            return unsafe { super::simd::run8(self, rays, k0, k1, acc) };
        }
        let mut taken = Taken::default();
        for h in [0, 4] {
            let quad = |v: &[i32; 8]| -> [i32; 4] { std::array::from_fn(|l| v[h + l]) };
            let rays4: [Ray; 4] = std::array::from_fn(|l| rays[h + l]);
            let mut acc4: [[f32; 4]; 4] = std::array::from_fn(|l| acc[h + l]);
            taken += self.run4(&rays4, quad(&k0), quad(&k1), &mut acc4);
            acc[h..h + 4].copy_from_slice(&acc4);
        }
        taken
    }
}

/// What the march accumulates over runs of samples of one constant classified value `sample`
/// (premultiplied), in closed form, stopping where the march would: `of(n)` for a run of n
/// samples (a MEAN item's pixel), where the march stops worked out once.
#[derive(Clone, Copy, Debug)]
pub struct ConstantRun {
    sample: [f32; 4],
    a: f64,
    /// The samples after which the march stops (the first that brings the opacity to the
    /// threshold), for an opacity below 1.
    stop: f64,
}

impl ConstantRun {
    pub fn new(sample: [f32; 4], termination: f32) -> ConstantRun {
        let a = sample[3] as f64;
        let stop =
            if a > 0.0 && a < 1.0 { ((1.0 - termination as f64).ln() / (1.0 - a).ln()).ceil().max(1.0) } else { 1.0 };
        ConstantRun { sample, a, stop }
    }

    pub fn of(&self, n: i32) -> [f32; 4] {
        let (sample, a) = (self.sample, self.a);
        if n <= 0 || a <= 0.0 {
            return [0.0; 4];
        }
        let n = if a >= 1.0 { 1 } else { (n as f64).min(self.stop) as i32 };
        let opacity = 1.0 - (1.0 - a).powi(n);
        let scale = (opacity / a) as f32;
        [sample[0] * scale, sample[1] * scale, sample[2] * scale, opacity as f32]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adjacent_boxes_split_a_ray_without_gaps_or_overlap() {
        let dims = [17, 9, 5];
        let whole = OwnedBox::grid(dims);
        let halves = [OwnedBox::new([0, 0, 0], [8, 9, 5], dims), OwnedBox::new([8, 0, 0], [17, 9, 5], dims)];
        let ray = Ray { origin: [-3.0, 4.0, 2.0], dir: [0.9, 0.1, 0.05], world_dir: [1.0, 0.0, 0.0] };
        for dt in [0.5f32, 0.37, 1.0, 0.01] {
            let (a0, a1) = whole.samples(&ray, dt).unwrap();
            let (l0, l1) = halves[0].samples(&ray, dt).unwrap();
            let (r0, r1) = halves[1].samples(&ray, dt).unwrap();
            assert_eq!((a0, a1), (l0, r1));
            assert_eq!(l1 + 1, r0);
        }
    }

    #[test]
    fn rays_that_miss_have_no_samples() {
        let b = OwnedBox::grid([4, 4, 4]);
        let ray = Ray { origin: [10.0, 10.0, -5.0], dir: [0.0, 0.0, 1.0], world_dir: [0.0, 0.0, 1.0] };
        assert_eq!(b.samples(&ray, 0.5), None);
    }

    /// The portable four-lane march (what CPUs without AVX2 run) against `run`, bit for bit,
    /// shaded and not, with lanes that miss the box.
    #[test]
    fn four_lanes_equal_the_scalar_march() {
        use crate::render::transfer::{Scale, TransferFunction};
        let (lo, hi) = ([8usize, 8, 8], [24usize, 24, 24]);
        let (base, padded) = crate::brick::LeafBox { lo, hi }.padded();
        let data: Vec<f32> = (0..padded.iter().product::<usize>())
            .map(|i| 1.0 + ((i as f32 * 0.618).fract() * 2.0) * ((i / 97) % 3) as f32)
            .collect();
        let block = VoxelBlock::new(&data, base.map(|b| b as i32), padded);
        let bounds = OwnedBox::new(lo, hi, [32, 32, 32]);
        let tf = TransferFunction {
            colors: vec![[0.0, 0.2, 1.0], [1.0, 0.5, 0.0], [0.3, 1.0, 0.3]],
            range: None,
            scale: Scale::Linear,
            opacity: vec![[1.2, 0.0], [2.0, 0.4], [4.0, 0.1]],
            unit: None,
        };
        let classifier = tf.classifier([1.0, 5.0], 0.5).unwrap();
        let shading = Shading::default();
        for shaded in [false, true] {
            let march = March {
                block,
                classifier: &classifier,
                shading: shaded.then_some(&shading),
                inv_spacing: [1.0; 3],
                dt: 0.5,
                termination: 0.999,
                skip: None,
                ceilings: None,
            };
            let mut used = 0;
            for i in 0..50 {
                let rays: [Ray; 4] = std::array::from_fn(|l| {
                    let d = [0.2 + 0.01 * i as f32, 0.1 - 0.003 * i as f32, 1.0];
                    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    let dir = d.map(|v| v / n);
                    Ray {
                        origin: [4.0 + 0.4 * i as f32 + 0.9 * l as f32, 6.0 + 0.3 * i as f32, -3.0],
                        dir,
                        world_dir: dir,
                    }
                });
                let runs: [(i32, i32); 4] = std::array::from_fn(|l| bounds.samples(&rays[l], 0.5).unwrap_or((1, 0)));
                let mut wide = [[0.0f32; 4]; 4];
                let taken = march.run4(&rays, runs.map(|r| r.0), runs.map(|r| r.1), &mut wide);
                let mut want = Taken::default();
                for l in 0..4 {
                    let mut px = [0.0f32; 4];
                    if runs[l].0 <= runs[l].1 {
                        want += march.run(&rays[l], runs[l].0, runs[l].1, &mut px);
                        used += 1;
                    }
                    assert_eq!(wide[l].map(f32::to_bits), px.map(f32::to_bits), "ray {i} lane {l}, shaded {shaded}");
                }
                assert_eq!(taken, want);
            }
            assert!(used > 100, "{used} lanes met the box");
        }
    }
}
