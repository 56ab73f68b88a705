//! The 1-D transfer function: a colour map over a value range (linear or log) and a
//! piecewise-linear opacity, alpha being the opacity of a slab `unit` world units thick (one
//! voxel length by default), clamped beyond its end points. `Classifier` is the transfer
//! function prepared for one sample step: per-sample opacity 1 - (1 - alpha)^(dt / unit),
//! colour lookup, and the exact "transparent over an interval" test that the item skip relies
//! on. A missing voxel (NaN) in a sample's stencil makes the sample NaN, and a NaN sample is
//! transparent.

use crate::error::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Scale {
    Linear,
    Log,
}

#[derive(Clone, Debug, PartialEq)]
pub struct TransferFunction {
    /// Colour map table, evenly spaced over the colour range; at least two entries.
    pub colors: Vec<[f32; 3]>,
    /// Colour range; None = the data's range.
    pub range: Option<[f64; 2]>,
    pub scale: Scale,
    /// Opacity control points (data value, alpha per `unit`), values ascending.
    pub opacity: Vec<[f64; 2]>,
    /// The thickness in world units that an alpha is the opacity of; None = one voxel length.
    pub unit: Option<f64>,
}

impl TransferFunction {
    pub fn validate(&self) -> Result<()> {
        let what = "transfer function";
        if self.colors.len() < 2 || self.colors.iter().flatten().any(|c| !(c.is_finite() && (0.0..=1.0).contains(c))) {
            return Err(Error::parameter(what, "the colour table needs at least two RGB entries in [0, 1]"));
        }
        if self.opacity.is_empty() {
            return Err(Error::parameter(what, "opacity needs at least one (value, alpha) point"));
        }
        for (i, &[v, a]) in self.opacity.iter().enumerate() {
            if !v.is_finite() || !(0.0..=1.0).contains(&a) {
                return Err(Error::parameter(
                    what,
                    format!("opacity point {i} = ({v}, {a}): the value must be finite and alpha in [0, 1]"),
                ));
            }
            if i > 0 && v < self.opacity[i - 1][0] {
                return Err(Error::parameter(
                    what,
                    format!(
                        "opacity points must be in ascending order of value: point {i} ({v}) comes after {}",
                        self.opacity[i - 1][0]
                    ),
                ));
            }
        }
        if let Some([lo, hi]) = self.range {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(Error::parameter(
                    what,
                    format!("range must have low < high, both finite, got ({lo}, {hi})"),
                ));
            }
        }
        if self.scale == Scale::Log && self.range.is_some_and(|[lo, _]| lo <= 0.0) {
            return Err(Error::parameter(what, "a log scale needs a range with low > 0"));
        }
        if let Some(unit) = self.unit {
            if !(unit.is_finite() && unit > 0.0) {
                return Err(Error::parameter(what, format!("unit must be finite and > 0, got {unit}")));
            }
        }
        Ok(())
    }

    /// Prepares the function for samples `steps_per_unit` of its `unit` apart (the sample step
    /// in world units over the unit) on data of range `data_range`.
    pub fn classifier(&self, data_range: [f32; 2], steps_per_unit: f64) -> Result<Classifier> {
        self.validate()?;
        let [mut lo, mut hi] = self.range.unwrap_or([data_range[0] as f64, data_range[1] as f64]);
        if self.scale == Scale::Log {
            if self.range.is_none() && lo <= 0.0 {
                return Err(Error::parameter(
                    "transfer function",
                    "a log scale over data with values <= 0 needs an explicit range with low > 0",
                ));
            }
            lo = lo.ln();
            hi = hi.ln();
        }
        if hi <= lo {
            // Constant data: every value maps to the middle of the colour map.
            lo -= 0.5;
            hi += 0.5;
        }
        let xs: Vec<f32> = self.opacity.iter().map(|p| p[0] as f32).collect();
        let alphas: Vec<f32> = self.opacity.iter().map(|p| p[1] as f32).collect();
        // Segment c holds the values with exactly c points below them: before the first point
        // and after the last the opacity is constant (slope 0), in between linear from the
        // point on its left.
        let n = xs.len();
        let segments = (0..=n)
            .map(|c| {
                let left = c.saturating_sub(1).min(n - 1);
                let slope = if c == 0 || c == n || xs[c] <= xs[c - 1] {
                    0.0
                } else {
                    (alphas[c] - alphas[c - 1]) / (xs[c] - xs[c - 1])
                };
                Segment { x: xs[left], alpha: alphas[left], slope }
            })
            .collect::<Vec<_>>();
        let column = |f: fn(&Segment) -> f32| {
            let mut c: Vec<f32> = segments.iter().map(f).collect();
            c.resize(c.len().max(8), *c.last().expect("there are n + 1 >= 2 segments"));
            c
        };
        let columns = SegmentColumns { x: column(|s| s.x), alpha: column(|s| s.alpha), slope: column(|s| s.slope) };
        let xs8 = (n <= 8).then(|| std::array::from_fn(|i| xs.get(i).copied().unwrap_or(f32::INFINITY)));
        let xs4 = (n <= 4).then(|| std::array::from_fn(|i| xs.get(i).copied().unwrap_or(f32::INFINITY)));
        Ok(Classifier {
            xs,
            alphas,
            segments,
            columns,
            xs8,
            xs4,
            colors: self.colors.iter().map(|&[r, g, b]| [r, g, b, 0.0]).collect(),
            color_steps: (0..self.colors.len())
                .map(|i| {
                    let (a, b) = (self.colors[i], self.colors.get(i + 1).copied().unwrap_or(self.colors[i]));
                    [b[0] - a[0], b[1] - a[1], b[2] - a[2], 0.0]
                })
                .collect(),
            color_scale: ((self.colors.len() - 1) as f64 / (hi - lo)) as f32,
            color_offset: (-lo * (self.colors.len() - 1) as f64 / (hi - lo)) as f32,
            log: self.scale == Scale::Log,
            correction: OpacityCorrection::new(steps_per_unit),
        })
    }
}

/// How `OpacityCorrection` computes 1 - (1 - alpha)^dt.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Correction {
    /// dt = 1: alpha itself.
    Identity,
    /// dt = 1/2 (the default step): 1 - sqrt(1 - alpha), exact to rounding.
    Sqrt,
    /// Any other step: interpolated in the table.
    Table,
}

/// 1 - (1 - alpha)^dt, the opacity of a step of dt for alpha per unit length. In closed form for
/// dt = 1 and 1/2; otherwise tabulated over alpha, since a `powf` per sample would cost more than
/// the trilinear interpolation: exact at alpha = 0 (zero opacity stays exactly zero), elsewhere
/// within 1e-6 except for alpha within 1e-3 of 1.
#[derive(Clone, Debug)]
pub(super) struct OpacityCorrection {
    pub(super) kind: Correction,
    /// Entry i: the value at alpha = i / CORRECTION_ENTRIES and the difference to the next
    /// entry's, side by side so that one load fetches both ends of an interval.
    pub(super) table: Vec<[f32; 2]>,
}

pub(super) const CORRECTION_ENTRIES: usize = 4096;

impl OpacityCorrection {
    fn new(dt: f64) -> Self {
        let kind = match dt {
            1.0 => Correction::Identity,
            0.5 => Correction::Sqrt,
            _ => Correction::Table,
        };
        let value = |i: usize| (1.0 - (1.0 - i as f64 / CORRECTION_ENTRIES as f64).powf(dt)) as f32;
        let table = match kind {
            Correction::Table => (0..CORRECTION_ENTRIES).map(|i| [value(i), value(i + 1) - value(i)]).collect(),
            _ => Vec::new(),
        };
        OpacityCorrection { kind, table }
    }

    #[inline(always)]
    fn apply(&self, alpha: f32) -> f32 {
        match self.kind {
            Correction::Identity => alpha,
            Correction::Sqrt => 1.0 - (1.0 - alpha).sqrt(),
            Correction::Table => {
                let x = alpha * CORRECTION_ENTRIES as f32;
                debug_assert!((0.0..=CORRECTION_ENTRIES as f32).contains(&x));
                // SAFETY: alpha is in [0, 1] (validated control points, linear in between), so x
                // is in [0, CORRECTION_ENTRIES] and the unchecked conversion cannot overflow.
                let i = (unsafe { x.to_int_unchecked::<u32>() } as usize).min(CORRECTION_ENTRIES - 1);
                let t = x - i as f32;
                // SAFETY: i < CORRECTION_ENTRIES, the table's length.
                let [a, d] = unsafe { *self.table.get_unchecked(i) };
                a + t * d
            }
        }
    }
}

/// One piece of the piecewise-linear opacity: `alpha + (v - x) * slope`.
#[derive(Clone, Copy, Debug)]
struct Segment {
    x: f32,
    alpha: f32,
    slope: f32,
}

/// The segments as three columns, padded with the last segment to at least eight entries, for
/// classifying eight samples at once (a table of eight fits one vector register).
#[derive(Clone, Debug)]
pub(super) struct SegmentColumns {
    pub(super) x: Vec<f32>,
    pub(super) alpha: Vec<f32>,
    pub(super) slope: Vec<f32>,
}

/// The transfer function prepared for one sample step: the exact piecewise-linear opacity, the
/// opacity correction for the step, and the colour map. `classify` is what every sample (and
/// every MEAN item) goes through; `transparent`, which the item skip relies on, evaluates the
/// same opacity function, so skipping never changes an image.
#[derive(Clone, Debug)]
pub struct Classifier {
    pub(super) xs: Vec<f32>,
    alphas: Vec<f32>,
    /// `xs.len() + 1` segments, indexed by the number of points below a value.
    segments: Vec<Segment>,
    pub(super) columns: SegmentColumns,
    /// Up to eight points padded with +inf (never below a value): a fixed-length count that
    /// compiles to a few vector compares.
    xs8: Option<[f32; 8]>,
    /// The same for up to four points (most transfer functions).
    xs4: Option<[f32; 4]>,
    /// The colour table, an entry (r, g, b, 0) per 16 bytes, and the difference from each entry
    /// to the next (zero after the last).
    pub(super) colors: Vec<[f32; 4]>,
    pub(super) color_steps: Vec<[f32; 4]>,
    /// The colour map's position of a value, `x * color_scale + color_offset` (in table
    /// entries, clamped to the table).
    pub(super) color_scale: f32,
    pub(super) color_offset: f32,
    pub(super) log: bool,
    pub(super) correction: OpacityCorrection,
}

impl Classifier {
    /// Premultiplied RGB and the opacity of one sample of value `v`, or None where the
    /// opacity is zero or `v` is NaN (a missing voxel in the sample's stencil).
    #[inline(always)]
    pub fn classify(&self, v: f32) -> Option<[f32; 4]> {
        let alpha = self.alpha(v);
        // Written so that a NaN alpha (of a NaN value) is refused too.
        if !(alpha > 0.0) {
            return None;
        }
        let a = self.correction.apply(alpha);
        let c = self.color(v);
        Some([c[0] * a, c[1] * a, c[2] * a, a])
    }

    /// Opacity per unit length at value `v`: the piecewise-linear function, clamped.
    #[inline(always)]
    pub fn alpha(&self, v: f32) -> f32 {
        // Counting the points below v, rather than searching, has no data-dependent branch:
        // a search's mispredictions cost more than the few compares of a transfer function.
        let below = match (&self.xs4, &self.xs8) {
            (Some(xs), _) => xs.iter().fold(0usize, |c, &x| c + (x < v) as usize),
            (None, Some(xs)) => xs.iter().fold(0usize, |c, &x| c + (x < v) as usize),
            (None, None) => self.xs.iter().fold(0usize, |c, &x| c + (x < v) as usize),
        };
        debug_assert!(below < self.segments.len());
        // SAFETY: below <= xs.len() and there are xs.len() + 1 segments.
        let s = unsafe { self.segments.get_unchecked(below) };
        (v - s.x).mul_add(s.slope, s.alpha)
    }

    /// Colour map at value `v` (straight colour).
    #[inline(always)]
    pub fn color(&self, v: f32) -> [f32; 3] {
        let x = if self.log {
            if v > 0.0 {
                v.ln()
            } else {
                f32::NEG_INFINITY
            }
        } else {
            v
        };
        let last = self.colors.len() - 1;
        let f = x.mul_add(self.color_scale, self.color_offset).clamp(0.0, last as f32);
        // SAFETY: f is in [0, last] (clamped, and not NaN: v is finite, x at worst -inf).
        let i = (unsafe { f.to_int_unchecked::<u32>() } as usize).min(last - 1);
        let t = f - i as f32;
        let (a, d) = (self.colors[i], self.color_steps[i]);
        [t.mul_add(d[0], a[0]), t.mul_add(d[1], a[1]), t.mul_add(d[2], a[2])]
    }

    /// True when the opacity is zero over the whole interval `[lo, hi]`: the maximum of a
    /// piecewise-linear function lies at an end of the interval or at a control point inside it
    /// (where both its stored alpha and the alpha computed there, which may round above it,
    /// must be zero).
    pub fn transparent(&self, lo: f32, hi: f32) -> bool {
        if self.alpha(lo) > 0.0 || self.alpha(hi) > 0.0 {
            return false;
        }
        self.xs.iter().zip(&self.alphas).all(|(&x, &a)| !(lo <= x && x <= hi) || (a == 0.0 && !(self.alpha(x) > 0.0)))
    }

    /// True when every sample interpolated from voxels whose finite values lie in `[lo, hi]`
    /// is transparent: the interval widened by the rounding of trilinear interpolation (a few
    /// ulps of its largest magnitude; 2^-20 of it is more than twice that), then `transparent`.
    /// An empty interval (lo > hi: no finite voxel) is transparent, since a sample that reads a
    /// missing voxel is.
    pub fn transparent_samples(&self, lo: f32, hi: f32) -> bool {
        if !(lo <= hi) {
            return true;
        }
        let pad = lo.abs().max(hi.abs()) * (1.0 / (1u32 << 20) as f32) + f32::MIN_POSITIVE;
        self.transparent(lo - pad, hi + pad)
    }
}

/// Blinn-Phong shading with a head light (light and eye along the ray), two-sided.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shading {
    pub ambient: f32,
    pub diffuse: f32,
    pub specular: f32,
    pub shininess: f32,
}

impl Default for Shading {
    fn default() -> Self {
        Shading { ambient: 0.3, diffuse: 0.7, specular: 0.25, shininess: 24.0 }
    }
}

impl Shading {
    /// Lit premultiplied sample for a world-space gradient; a zero gradient leaves it unlit,
    /// and so does a NaN one (a missing voxel among the gradient's neighbours).
    #[inline(always)]
    pub fn apply(&self, sample: [f32; 4], gradient: [f32; 3], world_dir: [f32; 3]) -> [f32; 4] {
        let g2 = gradient[0] * gradient[0] + gradient[1] * gradient[1] + gradient[2] * gradient[2];
        if !(g2 > 0.0) {
            return sample;
        }
        let inv = 1.0 / g2.sqrt();
        // With the light at the eye the half vector is the light direction itself.
        let cos = ((gradient[0] * world_dir[0] + gradient[1] * world_dir[1] + gradient[2] * world_dir[2]) * inv).abs();
        let diffuse = self.ambient + self.diffuse * cos;
        let specular = self.specular * cos.powi(self.shininess as i32) * sample[3];
        // Premultiplied: a straight colour clamped to 1 is a premultiplied one clamped to alpha.
        let lit = |c: f32| (c * diffuse + specular).min(sample[3]);
        [lit(sample[0]), lit(sample[1]), lit(sample[2]), sample[3]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tf(opacity: Vec<[f64; 2]>) -> TransferFunction {
        TransferFunction {
            colors: vec![[0.0; 3], [1.0; 3]],
            range: Some([0.0, 10.0]),
            scale: Scale::Linear,
            opacity,
            unit: None,
        }
    }

    #[test]
    fn piecewise_linear_opacity_is_clamped_beyond_the_ends() {
        let c = tf(vec![[2.0, 0.0], [4.0, 0.5], [6.0, 0.1]]).classifier([0.0, 10.0], 1.0).unwrap();
        assert_eq!(c.alpha(0.0), 0.0);
        assert_eq!(c.alpha(3.0), 0.25);
        assert_eq!(c.alpha(4.0), 0.5);
        assert!((c.alpha(5.0) - 0.3).abs() < 1e-7);
        assert_eq!(c.alpha(9.0), 0.1);
        assert!(c.transparent(-5.0, 2.0));
        assert!(!c.transparent(-5.0, 2.001));
        assert!(!c.transparent(7.0, 8.0));
    }

    #[test]
    fn opacity_correction_matches_the_formula() {
        let c = tf(vec![[0.0, 0.3]]).classifier([0.0, 10.0], 0.5).unwrap();
        let want = 1.0 - (1.0f64 - 0.3).powf(0.5);
        assert!((c.classify(4.3).unwrap()[3] as f64 - want).abs() < 1e-6);
    }

    #[test]
    fn samples_are_transparent_exactly_where_the_opacity_is_zero() {
        let c = tf(vec![[2.0, 0.0], [2.0001, 0.8], [5.0, 0.0]]).classifier([0.0, 10.0], 0.5).unwrap();
        for i in 0..20000 {
            let v = i as f32 * 0.0005;
            assert_eq!(c.classify(v).is_none(), c.alpha(v) <= 0.0, "value {v}");
        }
    }

    #[test]
    fn out_of_order_points_and_bad_alphas_are_refused() {
        assert!(tf(vec![[2.0, 0.0], [1.0, 0.5]]).validate().is_err());
        assert!(tf(vec![[2.0, 1.5]]).validate().is_err());
        assert!(tf(vec![]).validate().is_err());
    }

    #[test]
    fn colour_spans_the_range() {
        let c = tf(vec![[0.0, 1.0]]).classifier([0.0, 1.0], 1.0).unwrap();
        assert_eq!(c.color(-1.0), [0.0; 3]);
        assert_eq!(c.color(5.0), [0.5; 3]);
        assert_eq!(c.color(11.0), [1.0; 3]);
    }
}
