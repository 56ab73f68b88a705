//! Eight rays at once in AVX2: `March::run` for eight rays, lane by lane the same operations in
//! the same order (fused multiply-adds exactly where `March::run` has `mul_add`), so the same
//! pixels bit for bit and the same sample counts as the scalar march and the reference renderer.
//!
//! Everything per sample is eight wide: positions, cell indices and fractions, trilinear
//! interpolation, the piecewise-linear opacity (segments looked up with a register permute),
//! the step correction, the colour map and front-to-back compositing. Table lookups are
//! scalar loads into vector lanes rather than `vgatherdps`, which is slower than eight loads on
//! the AMD cores this was tuned on (14 cycles against 8 for an L1-resident table).

use std::arch::x86_64::*;

use super::camera::Ray;
use super::raycast::{jump_axes, March, OwnedBox, Taken, JUMP_CAP, SLACK_PER_UNIT};
use super::transfer::{Classifier, Correction, Shading, CORRECTION_ENTRIES};

/// Whether this CPU runs `run8` (detected once by the standard library, then a load). Every
/// CPU with AVX2 that x86-64 has seen also has FMA.
#[inline]
pub fn available() -> bool {
    is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") && is_x86_feature_detected!("popcnt")
}

/// Eight lanes of `f32` from a closure of the lane index.
#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn lanes(f: impl Fn(usize) -> f32) -> __m256 {
    let v: [f32; 8] = std::array::from_fn(f);
    _mm256_loadu_ps(v.as_ptr())
}

#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn to_array(v: __m256) -> [f32; 8] {
    let mut out = [0.0f32; 8];
    _mm256_storeu_ps(out.as_mut_ptr(), v);
    out
}

#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn indices(v: __m256i) -> [i32; 8] {
    let mut out = [0i32; 8];
    _mm256_storeu_si256(out.as_mut_ptr().cast(), v);
    // Through memory: eight scalar loads keep the vector pipes free, where the extracts
    // that the compiler would otherwise pick compete with the arithmetic for them.
    std::hint::black_box(out)
}

/// `table[offset[l] + shift]` in lane l, by scalar loads.
///
/// # Safety
/// Every `offset[l] + shift` must be a valid index of the allocation `table` points into.
#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn gather(table: *const f32, offset: &[i32; 8], shift: usize) -> __m256 {
    let t = table.add(shift);
    let at = |l: usize| *t.offset(offset[l] as isize);
    _mm256_setr_ps(at(0), at(1), at(2), at(3), at(4), at(5), at(6), at(7))
}

/// `(table[offset[l] + shift], table[offset[l] + shift + 1])` in lane l of the two vectors: the
/// two floats are adjacent, so each lane is one 64-bit load.
///
/// # Safety
/// Every `offset[l] + shift + 1` must be a valid index of the allocation `table` points into.
#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn gather_pairs(table: *const f32, offset: &[i32; 8], shift: isize) -> (__m256, __m256) {
    let pair = |l: usize| _mm_loadu_si64(table.offset(offset[l] as isize + shift).cast());
    let two = |a: usize, b: usize| _mm_castsi128_ps(_mm_unpacklo_epi64(pair(a), pair(b)));
    // [x0 y0 x1 y1 | x4 y4 x5 y5] and [x2 y2 x3 y3 | x6 y6 x7 y7], then even and odd floats.
    let front = _mm256_set_m128(two(4, 5), two(0, 1));
    let back = _mm256_set_m128(two(6, 7), two(2, 3));
    (_mm256_shuffle_ps::<0b10_00_10_00>(front, back), _mm256_shuffle_ps::<0b11_01_11_01>(front, back))
}

/// The four floats at `table + offset[l] + shift` in lane l, as four vectors (a 4 x 4 transpose
/// in each half): the rows of the colour tables, or four neighbours along x.
///
/// # Safety
/// Every `offset[l] + shift + 3` must be a valid index of the allocation `table` points into
/// (and `offset[l] + shift >= 0`).
#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn gather_quads(table: *const f32, offset: &[i32; 8], shift: isize) -> [__m256; 4] {
    let row = |l: usize| _mm_loadu_ps(table.offset(offset[l] as isize + shift));
    let y: [__m256; 4] = std::array::from_fn(|l| _mm256_set_m128(row(l + 4), row(l)));
    let (t0, t1) = (_mm256_unpacklo_ps(y[0], y[1]), _mm256_unpacklo_ps(y[2], y[3]));
    let (t2, t3) = (_mm256_unpackhi_ps(y[0], y[1]), _mm256_unpackhi_ps(y[2], y[3]));
    [
        _mm256_shuffle_ps::<0b01_00_01_00>(t0, t1),
        _mm256_shuffle_ps::<0b11_10_11_10>(t0, t1),
        _mm256_shuffle_ps::<0b01_00_01_00>(t2, t3),
        _mm256_shuffle_ps::<0b11_10_11_10>(t2, t3),
    ]
}

/// The first three floats of the 16-byte rows at float offsets `offset[l]` of `rows` (four
/// times the row index, computed in vector registers before the offsets go through memory).
///
/// # Safety
/// Every `offset[l] / 4` must be a valid index of the allocation `rows` points into.
#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn gather_rows(rows: *const [f32; 4], offset: &[i32; 8]) -> [__m256; 3] {
    let [r, g, b, _] = gather_quads(rows.cast(), offset, 0);
    [r, g, b]
}

#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn lerp(a: __m256, b: __m256, t: __m256) -> __m256 {
    _mm256_add_ps(a, _mm256_mul_ps(t, _mm256_sub_ps(b, a)))
}

/// `Shading::apply` eight wide for world-space gradients `g` and view directions `view`.
#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn shade(shading: &Shading, s: [__m256; 4], g: [__m256; 3], view: &[__m256; 3]) -> [__m256; 4] {
    let g2 =
        _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(g[0], g[0]), _mm256_mul_ps(g[1], g[1])), _mm256_mul_ps(g[2], g[2]));
    let one = _mm256_set1_ps(1.0);
    let inv = _mm256_div_ps(one, _mm256_sqrt_ps(g2));
    let dot = _mm256_add_ps(
        _mm256_add_ps(_mm256_mul_ps(g[0], view[0]), _mm256_mul_ps(g[1], view[1])),
        _mm256_mul_ps(g[2], view[2]),
    );
    let cos = _mm256_andnot_ps(_mm256_set1_ps(-0.0), _mm256_mul_ps(dot, inv));
    let diffuse = _mm256_add_ps(_mm256_set1_ps(shading.ambient), _mm256_mul_ps(_mm256_set1_ps(shading.diffuse), cos));
    // `powi` as the runtime's __powisf2 computes it: square and multiply over the bits.
    let exponent = shading.shininess as i32;
    let (mut x, mut power, mut bits) = (cos, one, exponent.unsigned_abs());
    loop {
        if bits & 1 != 0 {
            power = _mm256_mul_ps(power, x);
        }
        bits >>= 1;
        if bits == 0 {
            break;
        }
        x = _mm256_mul_ps(x, x);
    }
    if exponent < 0 {
        power = _mm256_div_ps(one, power);
    }
    let a = s[3];
    let specular = _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(shading.specular), power), a);
    // A zero or NaN gradient leaves the sample unlit.
    let lit_here = _mm256_cmp_ps::<_CMP_GT_OQ>(g2, _mm256_setzero_ps());
    let lit = |c: __m256| {
        let l = _mm256_min_ps(_mm256_add_ps(_mm256_mul_ps(c, diffuse), specular), a);
        _mm256_blendv_ps(c, l, lit_here)
    };
    [lit(s[0]), lit(s[1]), lit(s[2]), a]
}

/// `Classifier::classify` eight wide, in two parts: `opacity` gives alpha and the mask of
/// lanes whose opacity is above zero (the others are the lanes `classify` returns None for),
/// `colour` the premultiplied RGBA (garbage in the other lanes), so that a sample where no
/// lane shows skips the second part.
///
/// The const parameters are the classifier's shape, fixed for a whole march so that its loop
/// holds no tests of them: `LOG` its scale, `CORRECTION` its opacity correction (0 identity,
/// 1 square root, 2 table, as `Correction`), `POINTS` the number of opacity points: at most
/// 2, 4 or 7 (a fixed count against `Wide::xs`, padded with +inf), segments looked up in
/// registers; 0 for more, counted over `Classifier::xs` and looked up in memory.
#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn opacity<const POINTS: usize>(w: &Wide, v: __m256) -> (__m256, __m256) {
    let c = w.classifier;
    let zero = _mm256_setzero_ps();
    // The number of opacity points below v, then that segment's line.
    let mut below = _mm256_setzero_si256();
    let count = |below: __m256i, x: __m256| {
        let lt = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(x, v));
        _mm256_sub_epi32(below, lt)
    };
    if POINTS > 0 {
        // At most 2, 4 or 7 points (padded with +inf, which is never below a value).
        for &x in &w.xs[..POINTS] {
            below = count(below, x);
        }
    } else {
        for &x in &c.xs {
            below = count(below, _mm256_set1_ps(x));
        }
    }
    let (sx, sa, ss) = if POINTS > 0 {
        let table = |col: __m256| _mm256_permutevar8x32_ps(col, below);
        (table(w.columns[0]), table(w.columns[1]), table(w.columns[2]))
    } else {
        // SAFETY: below <= xs.len() and the columns have xs.len() + 1 entries.
        let cols = &c.columns;
        let at = indices(below);
        (gather(cols.x.as_ptr(), &at, 0), gather(cols.alpha.as_ptr(), &at, 0), gather(cols.slope.as_ptr(), &at, 0))
    };
    let alpha = _mm256_fmadd_ps(_mm256_sub_ps(v, sx), ss, sa);
    // `classify` returns None unless alpha > 0 (ordered: a NaN alpha is refused too): these
    // lanes are its complement.
    (alpha, _mm256_cmp_ps::<_CMP_GT_OQ>(alpha, zero))
}

/// The classifier's constants as vectors, set up once per march: opacity points, the segment
/// columns (their first eight entries) and the colour map's scale, offset and tables. Read from the classifier
/// inside the loop they would be loaded again at every step (the compiler cannot tell that the
/// stores of lane offsets leave them alone), on the sample's dependency chain; as locals they
/// are registers or loads from the stack that do not wait for anything. Measured on the
/// profile frame: 7% faster.
struct Wide<'a> {
    classifier: &'a Classifier,
    xs: [__m256; 7],
    columns: [__m256; 3],
    color_scale: __m256,
    color_offset: __m256,
    last: __m256,
    last_index: __m256i,
    colors: *const [f32; 4],
    color_steps: *const [f32; 4],
}

impl<'a> Wide<'a> {
    #[inline]
    #[target_feature(enable = "avx2,fma,popcnt")]
    unsafe fn new(c: &'a Classifier) -> Wide<'a> {
        let xs = std::array::from_fn(|i| _mm256_set1_ps(c.xs.get(i).copied().unwrap_or(f32::INFINITY)));
        let cols = &c.columns;
        // SAFETY: the columns are padded to at least eight entries.
        let columns = [&cols.x, &cols.alpha, &cols.slope].map(|col| _mm256_loadu_ps(col.as_ptr()));
        let last = c.colors.len() - 1;
        Wide {
            classifier: c,
            xs,
            columns,
            color_scale: _mm256_set1_ps(c.color_scale),
            color_offset: _mm256_set1_ps(c.color_offset),
            last: _mm256_set1_ps(last as f32),
            last_index: _mm256_set1_epi32(last as i32 - 1),
            colors: c.colors.as_ptr(),
            color_steps: c.color_steps.as_ptr(),
        }
    }
}

/// The rest of `Classifier::classify`: step correction and colour, premultiplied.
#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn colour<const LOG: bool, const CORRECTION: u8>(w: &Wide, v: __m256, alpha: __m256) -> [__m256; 4] {
    let c = w.classifier;
    let zero = _mm256_setzero_ps();
    let a = if CORRECTION == IDENTITY {
        alpha
    } else if CORRECTION == SQRT {
        let one = _mm256_set1_ps(1.0);
        _mm256_sub_ps(one, _mm256_sqrt_ps(_mm256_sub_ps(one, alpha)))
    } else {
        let x = _mm256_mul_ps(alpha, _mm256_set1_ps(CORRECTION_ENTRIES as f32));
        // Lanes with alpha <= 0 are clamped to entry 0 so that their loads stay in the table.
        let i = _mm256_max_epi32(
            _mm256_min_epi32(_mm256_cvttps_epi32(x), _mm256_set1_epi32(CORRECTION_ENTRIES as i32 - 1)),
            _mm256_setzero_si256(),
        );
        let t = _mm256_sub_ps(x, _mm256_cvtepi32_ps(i));
        // SAFETY: i < CORRECTION_ENTRIES, the table's length; an entry is two floats.
        let (value, step) = gather_pairs(c.correction.table.as_ptr().cast(), &indices(_mm256_slli_epi32::<1>(i)), 0);
        _mm256_add_ps(value, _mm256_mul_ps(t, step))
    };

    let x = if LOG {
        let v = to_array(v);
        lanes(|l| if v[l] > 0.0 { v[l].ln() } else { f32::NEG_INFINITY })
    } else {
        v
    };
    let f = _mm256_fmadd_ps(x, w.color_scale, w.color_offset);
    let f = _mm256_min_ps(_mm256_max_ps(f, zero), w.last);
    let i = _mm256_min_epi32(_mm256_cvttps_epi32(f), w.last_index);
    let t = _mm256_sub_ps(f, _mm256_cvtepi32_ps(i));
    let at = indices(_mm256_slli_epi32::<2>(i));
    // SAFETY: i <= len - 2 < the tables' length.
    let (base, step) = (gather_rows(w.colors, &at), gather_rows(w.color_steps, &at));
    let [r, g, b]: [__m256; 3] = std::array::from_fn(|ch| _mm256_fmadd_ps(t, step[ch], base[ch]));
    [_mm256_mul_ps(r, a), _mm256_mul_ps(g, a), _mm256_mul_ps(b, a), a]
}

/// `March::run` for eight rays: lane l composites samples `k0[l]..=k1[l]` of `rays[l]` into
/// `acc[l]` (an empty run, k0 > k1, takes none); returns the samples taken over all lanes.
///
/// # Safety
/// The CPU must support AVX2 (`available()`), and every sample of every run must lie in the
/// block's owned box, as `OwnedBox::samples` guarantees.
#[target_feature(enable = "avx2,fma,popcnt")]
pub unsafe fn run8(march: &March, rays: &[Ray; 8], k0: [i32; 8], k1: [i32; 8], acc: &mut [[f32; 4]; 8]) -> Taken {
    let c = march.classifier;
    let points = match c.xs.len() {
        0..=2 => 2,
        3..=4 => 4,
        5..=7 => 7,
        _ => 0,
    };
    let correction = match c.correction.kind {
        Correction::Identity => IDENTITY,
        Correction::Sqrt => SQRT,
        Correction::Table => TABLE,
    };
    // The classifier's shape as const parameters, one level at a time.
    macro_rules! by_skip {
        ($log:literal, $correction:ident, $points:literal, $shaded:literal) => {
            if march.skip.is_some() {
                run8_shaped::<$log, $correction, $points, $shaded, true>(march, rays, k0, k1, acc)
            } else {
                run8_shaped::<$log, $correction, $points, $shaded, false>(march, rays, k0, k1, acc)
            }
        };
    }
    macro_rules! by_points {
        ($log:literal, $correction:ident) => {
            match (points, march.shading.is_some()) {
                (2, false) => by_skip!($log, $correction, 2, false),
                (4, false) => by_skip!($log, $correction, 4, false),
                (7, false) => by_skip!($log, $correction, 7, false),
                (_, false) => by_skip!($log, $correction, 0, false),
                // Shaded marches are bound by the gradient: the general counts do.
                (0, true) => by_skip!($log, $correction, 0, true),
                (_, true) => by_skip!($log, $correction, 7, true),
            }
        };
    }
    macro_rules! by_correction {
        ($log:literal) => {
            match correction {
                IDENTITY => by_points!($log, IDENTITY),
                SQRT => by_points!($log, SQRT),
                _ => by_points!($log, TABLE),
            }
        };
    }
    if c.log {
        by_correction!(true)
    } else {
        by_correction!(false)
    }
}

const IDENTITY: u8 = 0;
const SQRT: u8 = 1;
const TABLE: u8 = 2;

#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn run8_shaped<
    const LOG: bool,
    const CORRECTION: u8,
    const POINTS: usize,
    const SHADED: bool,
    const SKIP: bool,
>(
    march: &March,
    rays: &[Ray; 8],
    k0: [i32; 8],
    k1: [i32; 8],
    acc: &mut [[f32; 4]; 8],
) -> Taken {
    // Each lane walks its own run from its own first sample: lane l starts at sample k0[l] and
    // moves on by one sample a step, or (SKIP) by the samples `Skip::jump` finds transparent.
    // The lanes start together, and idle only where their runs' lengths differ.
    if (0..8).all(|l| k1[l] < k0[l]) {
        return Taken::default();
    }

    let block = march.block;
    let data = block.data().as_ptr();
    let dims = block.dims();
    let (sy, sz) = (dims[0], dims[0] * dims[1]);
    debug_assert!(block.data().len() < i32::MAX as usize);
    let base = block.base();

    let origin: [__m256; 3] = std::array::from_fn(|a| lanes(|l| rays[l].origin[a]));
    let dir: [__m256; 3] = std::array::from_fn(|a| lanes(|l| rays[l].dir[a]));
    // The block's first voxel as an offset in the block's strides. The offset of a cell is
    // computed in wrapping i32 arithmetic from global coordinates: the wrapped partial sums
    // may overflow, the result (a small offset into the block) is exact.
    let base_offset =
        base[0].wrapping_add(base[1].wrapping_mul(sy as i32)).wrapping_add(base[2].wrapping_mul(sz as i32));
    let base_v = _mm256_set1_epi32(base_offset);
    let (sy_v, sz_v) = (_mm256_set1_epi32(sy as i32), _mm256_set1_epi32(sz as i32));
    // Idle lanes read the block's first own voxel (inside the ghost layers); their results
    // are discarded.
    let safe = _mm256_set1_epi32((1 + sy + sz) as i32);
    let k0_v = _mm256_loadu_si256(k0.as_ptr().cast());
    let k1_v = _mm256_loadu_si256(k1.as_ptr().cast());
    let dt = _mm256_set1_ps(march.dt);
    let one = _mm256_set1_ps(1.0);
    let termination = _mm256_set1_ps(march.termination);

    let view: [__m256; 3] = std::array::from_fn(|a| lanes(|l| rays[l].world_dir[a]));
    let inv_spacing: [__m256; 3] = march.inv_spacing.map(|v| _mm256_set1_ps(v));

    // `VoxelBlock::gradient` eight wide, the same arithmetic lane by lane: `o` the offsets of
    // the samples' cells, `frac` their fractions, `rows` the x pairs that the interpolation read
    // at offsets 0, sy, sz and sy + sz from the cell (the middle planes of the y and z
    // differences). A closure rather than a function: as a call of its own (target-feature
    // functions cannot be inlined always) it took a third of a shaded frame.
    // SAFETY (of its loads): every lane's cell has a voxel below and two above it in each axis
    // inside the block, as for the interpolation.
    let gradient = |o: &[i32; 8], frac: [__m256; 3], rows: [(__m256, __m256); 4]| -> [__m256; 3] {
        let (sy, sz) = (sy as isize, sz as isize);
        let [tx, ty, tz] = frac;
        let pairs = |shift: isize| gather_pairs(data, o, shift);
        let half = _mm256_set1_ps(0.5);
        let difference = |planes: [__m256; 4], t: __m256| {
            let [below, at, above, beyond] = planes;
            _mm256_mul_ps(half, _mm256_sub_ps(lerp(above, beyond, t), lerp(below, at, t)))
        };
        // `VoxelBlock::gradient`'s `plane`: across axis a (fraction ta), then axis b (tb), from
        // the corners at 0, +a, +b, +a+b.
        let plane = |c00, ca, cb, cab, ta, tb| lerp(lerp(c00, ca, ta), lerp(cb, cab, ta), tb);
        // x (a = y, b = z): planes at x - 1 ..= x + 2; each of the four (y, z) corners is four
        // neighbours along x, one 16-byte load a lane.
        let corner = |shift: isize| gather_quads(data, o, shift - 1);
        let (c00, c10, c01, c11) = (corner(0), corner(sy), corner(sz), corner(sy + sz));
        let gx = difference(std::array::from_fn(|j| plane(c00[j], c10[j], c01[j], c11[j], ty, tz)), tx);
        // y (a = z, b = x): planes at y - 1 ..= y + 2, from the x pairs at z and z + 1.
        let plane_y = |(z0, z1): ((__m256, __m256), (__m256, __m256))| plane(z0.0, z1.0, z0.1, z1.1, tz, tx);
        let [r00, r10, r01, r11] = rows;
        let gy = difference(
            [(pairs(-sy), pairs(sz - sy)), (r00, r01), (r10, r11), (pairs(2 * sy), pairs(2 * sy + sz))].map(plane_y),
            ty,
        );
        // z (a = x, b = y): planes at z - 1 ..= z + 2, from the x pairs at y and y + 1.
        let plane_z = |(y0, y1): ((__m256, __m256), (__m256, __m256))| plane(y0.0, y0.1, y1.0, y1.1, tx, ty);
        let gz = difference(
            [(pairs(-sz), pairs(sy - sz)), (r00, r10), (r01, r11), (pairs(2 * sz), pairs(2 * sz + sy))].map(plane_z),
            tz,
        );
        [gx, gy, gz]
    };

    // `Skip::jump`'s constants: per axis the direction's sign and 1 / |component|, the
    // macrocells' origin and strides, the slack.
    let jumps = march.skip.map(|skip| {
        let sign: [__m256; 3] = std::array::from_fn(|a| lanes(|l| jump_axes(rays[l].dir).0[a]));
        let inv: [__m256; 3] = std::array::from_fn(|a| lanes(|l| jump_axes(rays[l].dir).1[a]));
        let origin: [__m256i; 3] = skip.origin.map(|o| _mm256_set1_epi32(o));
        let strides = [_mm256_set1_epi32(skip.dims[0] as i32), _mm256_set1_epi32((skip.dims[0] * skip.dims[1]) as i32)];
        (skip.distances.as_ptr(), sign, inv, origin, strides, _mm256_set1_ps(skip.slack))
    });
    let inv_dt = _mm256_set1_ps(1.0 / march.dt);
    let next = _mm256_add_epi32(k1_v, _mm256_set1_epi32(1));

    let wide = Wide::new(march.classifier);
    let mut c: [__m256; 4] = std::array::from_fn(|i| lanes(|l| acc[l][i]));
    let mut taken = Taken::default();
    let mut k = k0_v;
    loop {
        let live = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(c[3], termination));
        // k <= k1 and the ray still open (k >= k0 from the start; an empty run has k1 < k0).
        let outside = _mm256_cmpgt_epi32(k, k1_v);
        let active = _mm256_andnot_si256(outside, live);
        if _mm256_movemask_ps(_mm256_castsi256_ps(active)) == 0 {
            // Every lane is past its run or stopped by opacity: neither comes back.
            break;
        }

        // `position`: origin + dir * (k dt), with t = k dt rounded as the scalar march
        // rounds it (the conversion rounds to nearest, as `k as f32` does).
        let t = _mm256_mul_ps(_mm256_cvtepi32_ps(k), dt);
        let p: [__m256; 3] = std::array::from_fn(|a| _mm256_fmadd_ps(dir[a], t, origin[a]));
        // `VoxelBlock::value`: truncation is the floor of these non-negative positions.
        let cell: [__m256i; 3] = std::array::from_fn(|a| _mm256_cvttps_epi32(p[a]));

        // `Skip::lookup` and `Skip::jump` for the lanes in their runs: `jump` holds the samples
        // each lane moves on by at the end of this step (1 for a sample that is interpolated).
        let (mut idle, mut step) = (outside, _mm256_set1_epi32(1));
        if SKIP {
            let (distances, sign, inv, m0, strides, slack) = jumps.unwrap_unchecked();
            let m: [__m256i; 3] = std::array::from_fn(|a| _mm256_srai_epi32::<2>(_mm256_sub_epi32(cell[a], m0[a])));
            let at = _mm256_add_epi32(
                _mm256_add_epi32(m[0], _mm256_mullo_epi32(m[1], strides[0])),
                _mm256_mullo_epi32(m[2], strides[1]),
            );
            // Lanes past their run may be anywhere: they read macrocell 0.
            let at = indices(_mm256_andnot_si256(outside, at));
            let byte = |l: usize| *distances.offset(at[l] as isize) as i32;
            let d = _mm256_setr_epi32(byte(0), byte(1), byte(2), byte(3), byte(4), byte(5), byte(6), byte(7));
            // Lanes in their runs, still open, at a sample in a transparent macrocell.
            let clear = _mm256_and_si256(active, _mm256_cmpgt_epi32(d, _mm256_setzero_si256()));
            if _mm256_movemask_ps(_mm256_castsi256_ps(clear)) != 0 {
                let slack = _mm256_fmadd_ps(t, _mm256_set1_ps(SLACK_PER_UNIT), slack);
                let reach = (0..3)
                    .map(|a| {
                        // The cube's face ahead: m + d going up, m - d + 1 going down.
                        let up = _mm256_cmp_ps::<_CMP_GT_OQ>(sign[a], _mm256_setzero_ps());
                        let face = _mm256_blendv_epi8(
                            _mm256_sub_epi32(_mm256_add_epi32(m[a], _mm256_set1_epi32(1)), d),
                            _mm256_add_epi32(m[a], d),
                            _mm256_castps_si256(up),
                        );
                        let face = _mm256_cvtepi32_ps(_mm256_add_epi32(m0[a], _mm256_slli_epi32::<2>(face)));
                        _mm256_mul_ps(_mm256_sub_ps(_mm256_mul_ps(_mm256_sub_ps(face, p[a]), sign[a]), slack), inv[a])
                    })
                    .reduce(|a, b| _mm256_min_ps(a, b))
                    .unwrap_unchecked();
                let n = _mm256_mul_ps(reach, inv_dt);
                let n = _mm256_min_ps(_mm256_max_ps(n, _mm256_setzero_ps()), _mm256_set1_ps(JUMP_CAP));
                let n = _mm256_add_epi32(_mm256_cvttps_epi32(n), _mm256_set1_epi32(1));
                // No further than one past the run.
                let n = _mm256_min_epi32(n, _mm256_sub_epi32(next, k));
                taken.skipped += lane_sum(_mm256_and_si256(clear, n));
                // (Letting the lanes at visible samples wait until more of them are, so that
                // fewer lanes idle in the steps that interpolate, was slower.)
                step = _mm256_blendv_epi8(step, n, clear);
                idle = _mm256_or_si256(idle, clear);
            }
        }
        let visible_lanes = _mm256_andnot_si256(idle, live);
        let mask = _mm256_movemask_ps(_mm256_castsi256_ps(visible_lanes));
        k = _mm256_add_epi32(k, step);
        if SKIP && mask == 0 {
            continue;
        }
        taken.samples += mask.count_ones() as u64;

        let frac: [__m256; 3] = std::array::from_fn(|a| _mm256_sub_ps(p[a], _mm256_cvtepi32_ps(cell[a])));
        let o = _mm256_add_epi32(
            _mm256_add_epi32(cell[0], _mm256_mullo_epi32(cell[1], sy_v)),
            _mm256_mullo_epi32(cell[2], sz_v),
        );
        let o = _mm256_sub_epi32(o, base_v);
        // Lanes outside their run (or in a transparent macrocell) read the safe voxel. The
        // choice depends on k alone, not on the opacity so far: the loads and everything after
        // them then do not wait for the previous sample's compositing, and consecutive samples
        // overlap in the pipeline.
        let o = indices(_mm256_blendv_epi8(o, safe, idle));
        // SAFETY: lanes in their run sample inside the owned box, whose cells and their +1
        // neighbours lie in the padded block.
        let [tx, ty, tz] = frac;
        let (ux, uy, uz) = (_mm256_sub_ps(one, tx), _mm256_sub_ps(one, ty), _mm256_sub_ps(one, tz));
        let (w00, w10, w01, w11) =
            (_mm256_mul_ps(uy, uz), _mm256_mul_ps(ty, uz), _mm256_mul_ps(uy, tz), _mm256_mul_ps(ty, tz));
        // Each row's pair is used as soon as it is loaded; a shaded march keeps them for the
        // gradient, whose y and z differences have them as middle planes.
        let mut rows = [(one, one); 4];
        let mut row = |i: usize| {
            let (v0, v1) = gather_pairs(data, &o, [0, sy, sz, sy + sz][i] as isize);
            if SHADED {
                rows[i] = (v0, v1);
            }
            _mm256_fmadd_ps(v1, tx, _mm256_mul_ps(v0, ux))
        };
        let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
        let value = _mm256_add_ps(
            _mm256_fmadd_ps(r1, w10, _mm256_mul_ps(r0, w00)),
            _mm256_fmadd_ps(r3, w11, _mm256_mul_ps(r2, w01)),
        );

        let (alpha, visible) = opacity::<POINTS>(&wide, value);
        let keep = _mm256_and_ps(visible, _mm256_castsi256_ps(_mm256_andnot_si256(idle, active)));
        if _mm256_movemask_ps(keep) == 0 {
            // Nothing shows here: no colour, light or compositing (which would add zeros).
            continue;
        }
        let mut s = colour::<LOG, CORRECTION>(&wide, value, alpha);
        if let (true, Some(shading)) = (SHADED, march.shading) {
            let g = gradient(&o, frac, rows);
            let g: [__m256; 3] = std::array::from_fn(|a| _mm256_mul_ps(g[a], inv_spacing[a]));
            s = shade(shading, s, g, &view);
        }
        // Lanes that add nothing add exact zeros: c + w * 0 = c.
        let w = _mm256_sub_ps(one, c[3]);
        for i in 0..4 {
            c[i] = _mm256_fmadd_ps(w, _mm256_and_ps(s[i], keep), c[i]);
        }
    }
    let c = c.map(|v| to_array(v));
    for (l, px) in acc.iter_mut().enumerate() {
        *px = std::array::from_fn(|i| c[i][l]);
    }
    taken
}

/// The sum of eight i32 lanes (non-negative here).
#[inline]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn lane_sum(v: __m256i) -> u64 {
    let x = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let x = _mm_add_epi32(x, _mm_shuffle_epi32::<0b01_00_11_10>(x));
    let x = _mm_add_epi32(x, _mm_shuffle_epi32::<0b10_11_00_01>(x));
    _mm_cvtsi128_si32(x) as u32 as u64
}

/// `OwnedBox::samples` for eight rays: lane l holds the run `[k0, k1]` of `rays[l]`, or
/// `(1, 0)` where the ray has no sample in the box. The same runs, from the same definition:
/// a slab estimate (here in f32, with more slack) that overlaps the run, then walks that test
/// the f32 positions themselves, eight lanes at a time.
///
/// # Safety
/// The CPU must support AVX2 (`available()`).
#[target_feature(enable = "avx2,fma,popcnt")]
pub unsafe fn samples8(bounds: &OwnedBox, rays: &[Ray; 8], dt: f32) -> ([i32; 8], [i32; 8]) {
    let origin: [__m256; 3] = std::array::from_fn(|a| lanes(|l| rays[l].origin[a]));
    let dir: [__m256; 3] = std::array::from_fn(|a| lanes(|l| rays[l].dir[a]));
    let (zero, inf) = (_mm256_setzero_ps(), _mm256_set1_ps(f32::INFINITY));
    let mut t0 = zero;
    let mut t1 = inf;
    let mut miss = _mm256_setzero_ps();
    for a in 0..3 {
        let (lo, hi) = (_mm256_set1_ps(bounds.lo[a]), _mm256_set1_ps(bounds.hi[a]));
        let (o, d) = (origin[a], dir[a]);
        // A ray parallel to the slab is inside it everywhere or nowhere.
        let parallel = _mm256_cmp_ps::<_CMP_EQ_OQ>(d, zero);
        let out = _mm256_or_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(o, lo), _mm256_cmp_ps::<_CMP_GT_OQ>(o, hi));
        miss = _mm256_or_ps(miss, _mm256_and_ps(parallel, out));
        // An estimate: products with 1 / d (lanes with d = 0 are replaced below).
        let inv = _mm256_div_ps(_mm256_set1_ps(1.0), d);
        let ta = _mm256_mul_ps(_mm256_sub_ps(lo, o), inv);
        let tb = _mm256_mul_ps(_mm256_sub_ps(hi, o), inv);
        // The positions are rounded to f32: near a face their error is up to an ulp of the
        // face's coordinate, which along a ray that grazes the face is a long way in t.
        let widen = _mm256_mul_ps(_mm256_set1_ps(bounds.position_ulps(a)), _mm256_andnot_ps(_mm256_set1_ps(-0.0), inv));
        let near = _mm256_sub_ps(_mm256_min_ps(ta, tb), widen);
        let far = _mm256_add_ps(_mm256_max_ps(ta, tb), widen);
        let near = _mm256_blendv_ps(near, _mm256_set1_ps(f32::NEG_INFINITY), parallel);
        let far = _mm256_blendv_ps(far, inf, parallel);
        t0 = _mm256_max_ps(t0, near);
        t1 = _mm256_min_ps(t1, far);
    }
    // Slack for f32 rounding in the estimate: half a sample and a relative 1e-4 of the
    // distance, far beyond the few ulps the slab can be off by. (Every sample of slack costs
    // a step of each walk below: two samples of it cost 1.2% of a frame.)
    let inv_dt = _mm256_set1_ps(1.0 / dt);
    let reach = _mm256_max_ps(_mm256_andnot_ps(_mm256_set1_ps(-0.0), t0), _mm256_andnot_ps(_mm256_set1_ps(-0.0), t1));
    let slack = _mm256_add_ps(_mm256_set1_ps(0.5), _mm256_mul_ps(_mm256_mul_ps(reach, _mm256_set1_ps(1e-4)), inv_dt));
    miss = _mm256_or_ps(
        miss,
        _mm256_cmp_ps::<_CMP_GT_OQ>(_mm256_sub_ps(t0, _mm256_mul_ps(slack, _mm256_set1_ps(dt))), t1),
    );
    // Estimates in samples, clamped to [0, limit] as floats before the conversion.
    let limit = i32::MAX / 2;
    let clamp = |k: __m256| _mm256_cvttps_epi32(_mm256_min_ps(_mm256_max_ps(k, zero), _mm256_set1_ps(limit as f32)));
    let mut k0 = clamp(_mm256_sub_ps(_mm256_mul_ps(t0, inv_dt), slack));
    let mut k1 = clamp(_mm256_add_ps(_mm256_mul_ps(t1, inv_dt), _mm256_add_ps(slack, _mm256_set1_ps(1.0))));
    let hit = _mm256_castps_si256(_mm256_xor_ps(miss, _mm256_castsi256_ps(_mm256_set1_epi32(-1))));

    let dt_v = _mm256_set1_ps(dt);
    let lo: [__m256; 3] = std::array::from_fn(|a| _mm256_set1_ps(bounds.lo[a]));
    let hi: [__m256; 3] = std::array::from_fn(|a| _mm256_set1_ps(bounds.hi[a]));
    // `OwnedBox::contains(position(ray, k, dt))` per lane.
    let contains = |k: __m256i| {
        let t = _mm256_mul_ps(_mm256_cvtepi32_ps(k), dt_v);
        let mut inside = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
        for a in 0..3 {
            let p = _mm256_fmadd_ps(dir[a], t, origin[a]);
            let below_hi = if bounds.hi_closed[a] {
                _mm256_cmp_ps::<_CMP_LE_OQ>(p, hi[a])
            } else {
                _mm256_cmp_ps::<_CMP_LT_OQ>(p, hi[a])
            };
            inside = _mm256_and_ps(inside, _mm256_and_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(p, lo[a]), below_hi));
        }
        _mm256_castps_si256(inside)
    };
    let any = |m: __m256i| _mm256_movemask_ps(_mm256_castsi256_ps(m)) != 0;
    let not = |m: __m256i| _mm256_xor_si256(m, _mm256_set1_epi32(-1));
    let one = _mm256_set1_epi32(1);
    // Forward from the low estimate to the first sample inside (or past the high estimate).
    let mut open = hit;
    loop {
        open = _mm256_andnot_si256(_mm256_cmpgt_epi32(k0, k1), open);
        let step = _mm256_and_si256(open, not(contains(k0)));
        if !any(step) {
            break;
        }
        k0 = _mm256_add_epi32(k0, _mm256_and_si256(step, one));
    }
    // `open` lanes have a sample inside at k0: back from the high estimate to the last one.
    loop {
        let step = _mm256_and_si256(open, not(contains(k1)));
        if !any(step) {
            break;
        }
        k1 = _mm256_sub_epi32(k1, _mm256_and_si256(step, one));
    }
    // The estimates are only estimates: the runs are extended to their true ends.
    loop {
        let earlier = _mm256_sub_epi32(k0, one);
        let step =
            _mm256_and_si256(_mm256_and_si256(open, _mm256_cmpgt_epi32(k0, _mm256_setzero_si256())), contains(earlier));
        if !any(step) {
            break;
        }
        k0 = _mm256_blendv_epi8(k0, earlier, step);
    }
    loop {
        let later = _mm256_add_epi32(k1, one);
        let step =
            _mm256_and_si256(_mm256_and_si256(open, _mm256_cmpgt_epi32(_mm256_set1_epi32(limit), k1)), contains(later));
        if !any(step) {
            break;
        }
        k1 = _mm256_blendv_epi8(k1, later, step);
    }
    (indices(_mm256_blendv_epi8(one, k0, open)), indices(_mm256_blendv_epi8(_mm256_setzero_si256(), k1, open)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::raycast::{OwnedBox, Skip};
    use crate::render::transfer::{Scale, TransferFunction};

    /// A small xorshift generator: the test needs varied inputs, not statistical quality.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    fn transfer(opacity: Vec<[f64; 2]>, scale: Scale) -> TransferFunction {
        let colors = (0..7).map(|i| [i as f32 / 6.0, 1.0 - i as f32 / 6.0, (i % 3) as f32 / 2.0]).collect();
        TransferFunction { colors, range: Some([0.1, 3.0]), scale, opacity, unit: None }
    }

    /// Every classifier shape, eight lanes against the scalar march: the same bits in every
    /// channel and the same sample counts, with rays that stop early, miss, or start late;
    /// with and without the macrocell skip, which changes no bit and takes as many samples
    /// (interpolated plus jumped) as the march without it.
    fn eight_lanes_against_the_scalar_march(data: &[f32], lo: [usize; 3], hi: [usize; 3], seed: u64) -> [usize; 3] {
        let dims = [40, 40, 40];
        let (base, padded) = crate::brick::LeafBox { lo, hi }.padded();
        let mut rng = Rng(seed);
        let brick = crate::brick::Brick { data: data.to_vec(), base: base.map(|b| b as i32), dims: padded };
        let cells = crate::brick::macrocell::Macrocells::new(&brick);
        let block = brick.block();
        let bounds = OwnedBox::new(lo, hi, dims);
        let many: Vec<[f64; 2]> = (0..11).map(|i| [0.2 + 0.25 * i as f64, (i % 4) as f64 * 0.3]).collect();
        let shapes = [
            (vec![[0.5, 0.0], [2.5, 0.05]], Scale::Linear),
            // Transparent over the constant slab and below: whole samples with nothing to show.
            (vec![[1.4, 0.0], [2.0, 0.6]], Scale::Linear),
            (vec![[0.5, 0.0], [1.0, 0.9], [1.5, 0.0], [2.0, 0.0], [2.2, 1.0]], Scale::Linear),
            (many[..6].to_vec(), Scale::Log),
            (many.clone(), Scale::Linear),
            (many, Scale::Log),
        ];
        let (mut lanes_used, mut lanes_stopped, mut jumped) = (0, 0, 0);
        let glossy = Shading { ambient: 0.2, diffuse: 0.6, specular: 0.5, shininess: 7.0 };
        let lights = [None, Some(Shading::default()), Some(glossy)];
        let cases = shapes.iter().flat_map(|shape| [0.5, 1.0, 0.37].map(|dt| (shape, dt)));
        for ((opacity, scale), dt) in cases {
            for shading in lights {
                let classifier = transfer(opacity.clone(), *scale).classifier([0.05, 3.05], dt).unwrap();
                let distances = cells.distances(|[lo, hi]| !classifier.transparent_samples(lo, hi));
                let plain = March {
                    block,
                    classifier: &classifier,
                    shading: shading.as_ref(),
                    inv_spacing: if shading.is_some() { [1.0, 0.5, 2.0] } else { [1.0; 3] },
                    dt: dt as f32,
                    termination: 0.99,
                    skip: None,
                };
                let skipping = March { skip: Some(Skip::new(&cells, &distances)), ..plain };
                for _ in 0..40 {
                    // Eight neighbouring rays aimed at a random point of the box, from outside it.
                    let target: [f32; 3] =
                        std::array::from_fn(|a| lo[a] as f32 + 2.0 + (hi[a] - lo[a] - 4) as f32 * rng.next());
                    let d = [0.6 * rng.next() - 0.3, 0.6 * rng.next() - 0.3, 1.0];
                    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    let rays: [Ray; 8] = std::array::from_fn(|l| {
                        let dir = d.map(|v| v / n);
                        let origin = std::array::from_fn(|a| {
                            target[a] - 60.0 * dir[a] + if a == 0 { 0.9 * l as f32 - 3.0 } else { 0.0 }
                        });
                        Ray { origin, dir, world_dir: dir }
                    });
                    let runs: [(i32, i32); 8] =
                        std::array::from_fn(|l| bounds.samples(&rays[l], dt as f32).unwrap_or((1, 0)));
                    let start: [[f32; 4]; 8] =
                        std::array::from_fn(|l| if l % 3 == 0 { [0.1, 0.05, 0.0, 0.2] } else { [0.0; 4] });
                    let mut want = Taken::default();
                    let mut scalar = start;
                    for l in 0..8 {
                        if runs[l].0 <= runs[l].1 {
                            want += plain.run(&rays[l], runs[l].0, runs[l].1, &mut scalar[l]);
                            lanes_used += 1;
                            lanes_stopped += (scalar[l][3] >= 0.99) as usize;
                        }
                    }
                    assert_eq!(want.skipped, 0);
                    for march in [&plain, &skipping] {
                        let mut wide = start;
                        let taken = unsafe { run8(march, &rays, runs.map(|r| r.0), runs.map(|r| r.1), &mut wide) };
                        let mut lanes = start;
                        let mut one_by_one = Taken::default();
                        for l in 0..8 {
                            if runs[l].0 <= runs[l].1 {
                                one_by_one += march.run(&rays[l], runs[l].0, runs[l].1, &mut lanes[l]);
                            }
                        }
                        for l in 0..8 {
                            let bits = |px: [f32; 4]| px.map(f32::to_bits);
                            let what =
                                format!("lane {l}, {opacity:?}, dt {dt}, {shading:?}, skip {}", march.skip.is_some());
                            assert_eq!(bits(wide[l]), bits(lanes[l]), "{what}");
                            assert_eq!(bits(lanes[l]), bits(scalar[l]), "{what}");
                        }
                        assert_eq!(taken, one_by_one);
                        assert_eq!(taken.samples + taken.skipped, want.samples);
                        jumped += taken.skipped as usize;
                    }
                }
            }
        }
        [lanes_used, lanes_stopped, jumped]
    }

    #[test]
    fn eight_lanes_equal_the_scalar_march() {
        if !available() {
            return;
        }
        let (lo, hi) = ([32usize, 0, 16], [64usize, 32, 48]);
        let (_, padded) = crate::brick::LeafBox { lo, hi }.padded();
        let mut rng = Rng(0x9e3779b97f4a7c15);
        // Noise, except for a constant slab where the gradient is zero and shading leaves
        // samples unlit.
        let slab = padded[0] * padded[1] * 12;
        let data: Vec<f32> = (0..padded.iter().product::<usize>())
            .map(|i| if i < slab { 1.3 } else { 0.05 + 3.0 * rng.next() })
            .collect();
        let [used, stopped, _] = eight_lanes_against_the_scalar_march(&data, lo, hi, 0x2545f4914f6cdd1d);
        // The rays exercised both ends: most meet the box, some are stopped by opacity.
        assert!(used > 6000 && stopped > 300, "{used} lanes used, {stopped} stopped");
    }

    /// The same on a smooth field with missing voxels, where whole macrocells are transparent
    /// (below every transfer function's first point, or NaN) and rays jump over them.
    #[test]
    fn eight_lanes_equal_the_scalar_march_over_transparent_macrocells() {
        if !available() {
            return;
        }
        let (lo, hi) = ([8usize, 16, 0], [37usize, 40, 30]);
        let (base, padded) = crate::brick::LeafBox { lo, hi }.padded();
        let mut data = Vec::new();
        for k in 0..padded[2] {
            for j in 0..padded[1] {
                for i in 0..padded[0] {
                    let [x, y, z] = [i, j, k].map(|v| v as f32).map(|v| v - 1.0);
                    let [x, y, z] = [x + base[0] as f32 + 1.0, y + base[1] as f32 + 1.0, z + base[2] as f32 + 1.0];
                    let r = ((x - 22.0).powi(2) + (y - 28.0).powi(2) + (z - 15.0).powi(2)).sqrt();
                    // A blob above 1.4 at the centre over 0.1 (hidden by every shape but the
                    // first and the log ones), a hole of missing voxels off the centre.
                    let v = 0.1 + 2.9 * (-r * r / 40.0).exp() + 0.01 * (0.3 * x + 0.2 * y).sin();
                    let hole = (x - 12.0).abs() < 3.0 && (y - 30.0).abs() < 4.0;
                    data.push(if hole { f32::NAN } else { v });
                }
            }
        }
        let [used, _, jumped] = eight_lanes_against_the_scalar_march(&data, lo, hi, 0x9e3779b97f4a7c15);
        assert!(used > 6000 && jumped > 100_000, "{used} lanes used, {jumped} samples jumped");
    }

    /// Rays that graze a face (one direction component between 1e-7 and 1e-3) and cross its
    /// plane near the box's edge, where a run can be a few samples long and the slab estimate
    /// of where it starts is furthest from the decision on the f32 positions: the runs of
    /// `samples8` and `samples` against every sample tested one by one.
    #[test]
    fn runs_of_grazing_rays_equal_the_samples_tested_one_by_one() {
        if !available() {
            return;
        }
        let mut rng = Rng(0x7f4a7c159e3779b9);
        let dims = [300, 200, 100];
        let bounds = OwnedBox::new([100, 50, 0], [200, 150, 100], dims);
        let dt = 0.5f32;
        let (mut short, mut checked) = (0, 0);
        for _ in 0..400 {
            let rays: [Ray; 8] = std::array::from_fn(|_| {
                // Nearly along y, grazing x = 100 from below; crossing it at some y inside the
                // box, near its top face y = 150 now and then.
                let tiny = 10f32.powf(-7.0 + 4.0 * rng.next());
                let d = [tiny, 1.0, 0.02 * (rng.next() - 0.5)];
                let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                let dir = d.map(|v| v / n);
                let cross_y = if rng.next() < 0.5 { 150.0 - 4.0 * rng.next() } else { 50.0 + 100.0 * rng.next() };
                let back = cross_y - 20.0 - 100.0 * rng.next();
                // At y = back the ray is this far short of the plane x = 100.
                let gap = (cross_y - back) / dir[1] * dir[0];
                Ray { origin: [100.0 - gap, back, 50.0 + 40.0 * (rng.next() - 0.5)], dir, world_dir: dir }
            });
            let (k0, k1) = unsafe { samples8(&bounds, &rays, dt) };
            for l in 0..8 {
                let inside: Vec<i32> =
                    (0..2000).filter(|&k| bounds.contains(crate::render::raycast::position(&rays[l], k, dt))).collect();
                let want = match (inside.first(), inside.last()) {
                    (Some(&a), Some(&b)) => {
                        assert_eq!((b - a + 1) as usize, inside.len(), "a run has a gap");
                        (a, b)
                    }
                    _ => (1, 0),
                };
                short += (want.0 <= want.1 && want.1 - want.0 < 8) as usize;
                checked += 1;
                assert_eq!((k0[l], k1[l]), want, "samples8, lane {l}, ray {:?}", rays[l]);
                assert_eq!(bounds.samples(&rays[l], dt).unwrap_or((1, 0)), want, "samples, ray {:?}", rays[l]);
            }
        }
        assert!(short > 50, "{short} short runs of {checked}");
    }

    /// Eight lanes of `samples` against the scalar one, on rays that start inside the box, run
    /// along its faces or parallel to its axes, and miss it.
    #[test]
    fn eight_lane_runs_equal_the_scalar_runs() {
        if !available() {
            return;
        }
        let mut rng = Rng(0x2545f4914f6cdd1d);
        let dims = [50, 30, 20];
        let boxes = [
            OwnedBox::new([8, 0, 4], [24, 30, 20], dims),
            OwnedBox::grid(dims),
            OwnedBox::new([0, 10, 0], [50, 20, 10], dims),
        ];
        let mut hits = 0;
        for bounds in &boxes {
            for _ in 0..500 {
                let rays: [Ray; 8] = std::array::from_fn(|l| {
                    let mut d = [rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5];
                    // Some directions in a face's plane or along an axis.
                    if l % 4 == 1 {
                        d[(l / 4) % 3] = 0.0;
                    }
                    if l == 6 {
                        d = [0.0, 0.0, 1.0];
                    }
                    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-6);
                    let dir = d.map(|v| v / n);
                    let origin = if l % 3 == 0 {
                        [60.0 * rng.next(), 40.0 * rng.next(), 30.0 * rng.next()]
                    } else {
                        std::array::from_fn(|a| 0.5 * dims[a] as f32 - 40.0 * dir[a] + 10.0 * (rng.next() - 0.5))
                    };
                    // Exactly on voxel planes now and then.
                    let origin = if l == 7 { origin.map(|v: f32| v.round()) } else { origin };
                    Ray { origin, dir, world_dir: dir }
                });
                for dt in [0.5f32, 0.25, 1.0, 0.13] {
                    let (k0, k1) = unsafe { samples8(bounds, &rays, dt) };
                    for l in 0..8 {
                        let want = bounds.samples(&rays[l], dt).unwrap_or((1, 0));
                        assert_eq!((k0[l], k1[l]), want, "lane {l}, ray {:?}, dt {dt}", rays[l]);
                        hits += (want.0 <= want.1) as usize;
                    }
                }
            }
        }
        assert!(hits > 20000, "{hits} runs");
    }
}
