//! Numerically stable moments: count, mean, sum of squared deviations (M2), min and max,
//! merged with Chan et al.'s pairwise formulas so that no raw sum of squares is ever formed.
//!
//! A constant block stays exactly constant: its mean is the value itself and its M2 is 0.0, and
//! merging two blocks of the same constant leaves both untouched (the mean difference is 0).

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moments {
    pub count: f64,
    pub mean: f64,
    pub m2: f64,
    pub min: f64,
    pub max: f64,
}

impl Moments {
    pub const EMPTY: Moments = Moments { count: 0.0, mean: 0.0, m2: 0.0, min: f64::INFINITY, max: f64::NEG_INFINITY };

    /// Two-pass moments of the finite values of a set (exact mean, then squared deviations from
    /// it); NaN values (missing voxels) are left out.
    pub fn of<I>(values: I) -> Moments
    where
        I: Iterator<Item = f32> + Clone,
    {
        let values = values.filter(|v| !v.is_nan());
        let mut count = 0.0;
        let mut sum = 0.0;
        let mut min = f64::INFINITY;
        let mut max = f64::NEG_INFINITY;
        for v in values.clone() {
            let v = v as f64;
            count += 1.0;
            sum += v;
            min = min.min(v);
            max = max.max(v);
        }
        if count == 0.0 {
            return Moments::EMPTY;
        }
        if min == max {
            // The exact constant, so that a constant block has error exactly 0.
            return Moments { count, mean: min, m2: 0.0, min, max };
        }
        let mean = sum / count;
        let m2 = values.map(|v| (v as f64 - mean).powi(2)).sum();
        Moments { count, mean, m2, min, max }
    }

    /// Chan's pairwise merge.
    pub fn merge(&self, other: &Moments) -> Moments {
        if other.count == 0.0 {
            return *self;
        }
        if self.count == 0.0 {
            return *other;
        }
        let count = self.count + other.count;
        let delta = other.mean - self.mean;
        Moments {
            count,
            mean: self.mean + delta * (other.count / count),
            m2: self.m2 + other.m2 + delta * delta * (self.count * other.count / count),
            min: self.min.min(other.min),
            max: self.max.max(other.max),
        }
    }

    /// Population standard deviation.
    pub fn std(&self) -> f64 {
        if self.count == 0.0 {
            0.0
        } else {
            (self.m2 / self.count).max(0.0).sqrt()
        }
    }
}

/// Chan's merge of one element of moments kept as columns (count, mean, M2), in place: `acc`
/// becomes the moments of both sets (what the build does per voxel and per line over a span's
/// two halves). An empty side leaves the other as it is.
#[inline(always)]
pub fn merge_in_place(acc: (&mut f64, &mut f64, &mut f64), (cb, mean_b, m2_b): (f64, f64, f64)) {
    let (count, mean, m2) = acc;
    let ca = *count;
    let c = ca + cb;
    if cb > 0.0 {
        if ca > 0.0 {
            let delta = mean_b - *mean;
            *mean += delta * (cb / c);
            *m2 += m2_b + delta * delta * (ca * cb / c);
        } else {
            *mean = mean_b;
            *m2 = m2_b;
        }
    }
    *count = c;
}

/// `numerator / denominator` with the metric's conventions: 0/0 = 0, x/0 = +inf for x > 0.
#[inline]
pub fn ratio(numerator: f64, denominator: f64) -> f64 {
    if denominator == 0.0 {
        if numerator == 0.0 {
            0.0
        } else {
            f64::INFINITY
        }
    } else {
        numerator / denominator
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_block_has_zero_deviation_and_exact_mean() {
        let m = Moments::of(std::iter::repeat(0.1f32).take(1000));
        assert_eq!(m.mean, 0.1f32 as f64);
        assert_eq!(m.m2, 0.0);
        let merged = m.merge(&m).merge(&m);
        assert_eq!(merged.mean, 0.1f32 as f64);
        assert_eq!(merged.m2, 0.0);
        assert_eq!(merged.count, 3000.0);
    }

    #[test]
    fn merge_equals_direct_computation() {
        let a: Vec<f32> = (0..37).map(|i| ((i * 7919) % 101) as f32 * 0.37 + 1.0).collect();
        let b: Vec<f32> = (0..53).map(|i| ((i * 104729) % 97) as f32 * 0.11 + 3.0).collect();
        let merged = Moments::of(a.iter().copied()).merge(&Moments::of(b.iter().copied()));
        let all = Moments::of(a.iter().chain(b.iter()).copied());
        assert!((merged.mean - all.mean).abs() < 1e-12 * all.mean.abs());
        assert!((merged.m2 - all.m2).abs() < 1e-10 * all.m2);
        assert_eq!((merged.min, merged.max), (all.min, all.max));
    }

    #[test]
    fn ratio_conventions() {
        assert_eq!(ratio(0.0, 0.0), 0.0);
        assert_eq!(ratio(1.0, 0.0), f64::INFINITY);
        assert_eq!(ratio(1.0, 4.0), 0.25);
    }
}
