//! The 1-D transfer function: a colour map over a value range (linear or log) and a
//! piecewise-linear opacity in alpha per unit world length, clamped beyond its end points.
//! `Classifier` is the transfer function prepared for one sample step: per-sample opacity
//! 1 - (1 - alpha)^dt, colour lookup, and the exact "transparent over an interval" test that the
//! item skip relies on.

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
    /// Opacity control points (data value, alpha per unit world length), values ascending.
    pub opacity: Vec<[f64; 2]>,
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
                return Err(Error::parameter(what, format!("range must be finite with low < high, got ({lo}, {hi})")));
            }
        }
        if self.scale == Scale::Log && self.range.is_some_and(|[lo, _]| lo <= 0.0) {
            return Err(Error::parameter(what, "a log scale needs a range with low > 0"));
        }
        Ok(())
    }

    /// Prepares the function for sample step `dt` (world units) on data of range `data_range`.
    pub fn classifier(&self, data_range: [f32; 2], dt: f64) -> Result<Classifier> {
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
        let mut classifier = Classifier {
            xs,
            alphas,
            colors: self.colors.clone(),
            lo: lo as f32,
            inv_width: (1.0 / (hi - lo)) as f32,
            log: self.scale == Scale::Log,
            table: Vec::new(),
            kink: Vec::new(),
            table_lo: 0.0,
            table_scale: 0.0,
        };
        classifier.tabulate(self, data_range, dt);
        Ok(classifier)
    }
}

/// Cells of the classification table. 1024 entries of 16 bytes stay in L1.
const TABLE_CELLS: usize = 1024;

/// The transfer function prepared for one sample step.
///
/// Per sample, the premultiplied colour and opacity come from a table over value, linear
/// within each cell (`classify`). The table spans every value where the colour map or the
/// opacity changes; beyond it both are constant, so clamping is exact. Zero opacity is kept
/// exact: a cell without a control point is linear in opacity, so its interpolant is zero only
/// where the opacity is; a cell holding a control point (a "kink") checks the exact
/// piecewise-linear opacity first. That makes `transparent`, which the item skip relies on,
/// agree with what the samples draw.
#[derive(Clone, Debug)]
pub struct Classifier {
    xs: Vec<f32>,
    alphas: Vec<f32>,
    colors: Vec<[f32; 3]>,
    lo: f32,
    inv_width: f32,
    log: bool,
    /// `TABLE_CELLS + 1` edges: premultiplied RGB and per-sample opacity.
    table: Vec<[f32; 4]>,
    kink: Vec<bool>,
    table_lo: f32,
    table_scale: f32,
}

impl Classifier {
    fn tabulate(&mut self, tf: &TransferFunction, data_range: [f32; 2], dt: f64) {
        let [clo, chi] = tf.range.unwrap_or([data_range[0] as f64, data_range[1] as f64]);
        let first = self.xs[0] as f64;
        let last = self.xs[self.xs.len() - 1] as f64;
        let lo = clo.min(first);
        let mut hi = chi.max(last);
        if hi <= lo {
            hi = lo + 1.0;
        }
        let width = (hi - lo) / TABLE_CELLS as f64;
        let edge = |e: usize| lo + e as f64 * width;
        self.table = (0..=TABLE_CELLS)
            .map(|e| {
                let v = edge(e) as f32;
                let alpha = self.alpha(v) as f64;
                let a = (1.0 - (1.0 - alpha).powf(dt)) as f32;
                let c = self.color(v);
                [c[0] * a, c[1] * a, c[2] * a, a]
            })
            .collect();
        self.kink = (0..TABLE_CELLS)
            .map(|i| self.xs.iter().any(|&x| edge(i) <= x as f64 && x as f64 <= edge(i + 1)))
            .collect();
        self.table_lo = lo as f32;
        self.table_scale = (1.0 / width) as f32;
    }

    /// Premultiplied RGB and the opacity of one sample of value `v`, or None where the
    /// opacity is zero.
    #[inline(always)]
    pub fn classify(&self, v: f32) -> Option<[f32; 4]> {
        let u = ((v - self.table_lo) * self.table_scale).clamp(0.0, TABLE_CELLS as f32);
        // SAFETY: u is clamped to [0, TABLE_CELLS] (v is finite: the build refuses NaN and Inf),
        // so the unchecked conversion cannot overflow.
        debug_assert!(u.is_finite());
        let i = (unsafe { u.to_int_unchecked::<u32>() } as usize).min(TABLE_CELLS - 1);
        let t = u - i as f32;
        debug_assert!(i + 1 < self.table.len());
        // SAFETY: i <= TABLE_CELLS - 1 and the table has TABLE_CELLS + 1 entries.
        let (a, b, kink) = unsafe { (self.table.get_unchecked(i), self.table.get_unchecked(i + 1), *self.kink.get_unchecked(i)) };
        if kink && self.alpha(v) <= 0.0 {
            return None;
        }
        // Four lanes at once (one SSE lerp).
        let s: [f32; 4] = std::array::from_fn(|c| a[c] + t * (b[c] - a[c]));
        (s[3] > 0.0).then_some(s)
    }

    /// Opacity per unit length at value `v`: the piecewise-linear function, clamped.
    #[inline(always)]
    pub fn alpha(&self, v: f32) -> f32 {
        let xs = &self.xs[..];
        let last = xs.len() - 1;
        if v <= xs[0] {
            return self.alphas[0];
        }
        if v > xs[last] {
            return self.alphas[last];
        }
        // The first point at or above v; a linear scan beats a binary search for the handful of
        // points a transfer function has.
        let mut i = 1;
        while xs[i] < v {
            i += 1;
        }
        let t = (v - xs[i - 1]) / (xs[i] - xs[i - 1]);
        self.alphas[i - 1] + t * (self.alphas[i] - self.alphas[i - 1])
    }

    /// Colour map at value `v` (straight colour).
    pub fn color(&self, v: f32) -> [f32; 3] {
        let x = if self.log { if v > 0.0 { v.ln() } else { f32::NEG_INFINITY } } else { v };
        let u = ((x - self.lo) * self.inv_width).clamp(0.0, 1.0);
        let last = self.colors.len() - 1;
        let f = u * last as f32;
        let i = (f as usize).min(last - 1);
        let t = f - i as f32;
        let (a, b) = (self.colors[i], self.colors[i + 1]);
        [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])]
    }

    /// True when the opacity is zero over the whole interval `[lo, hi]`: the maximum of a
    /// piecewise-linear function lies at an end of the interval or at a control point inside it.
    pub fn transparent(&self, lo: f32, hi: f32) -> bool {
        if self.alpha(lo) > 0.0 || self.alpha(hi) > 0.0 {
            return false;
        }
        self.xs.iter().zip(&self.alphas).all(|(&x, &a)| !(lo <= x && x <= hi) || a == 0.0)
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
    /// Lit premultiplied sample for a world-space gradient; a zero gradient leaves it unlit.
    #[inline(always)]
    pub fn apply(&self, sample: [f32; 4], gradient: [f32; 3], world_dir: [f32; 3]) -> [f32; 4] {
        let g2 = gradient[0] * gradient[0] + gradient[1] * gradient[1] + gradient[2] * gradient[2];
        if g2 == 0.0 {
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
        TransferFunction { colors: vec![[0.0; 3], [1.0; 3]], range: Some([0.0, 10.0]), scale: Scale::Linear, opacity }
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
    fn the_table_is_transparent_exactly_where_the_opacity_is_zero() {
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
