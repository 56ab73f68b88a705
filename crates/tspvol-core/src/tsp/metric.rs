//! Error metrics (population standard deviations throughout).
//!
//! - `Cov`, the paper's: spatial error = s / |m| over all voxels and steps of a span; temporal
//!   error = the mean over voxels of s_i / |m_i| over the span's steps.
//! - `Range`: the same with every denominator replaced by the data set's range R = max - min, so
//!   that a tolerance reads as a fraction of the range and signed fields work.
//!
//! A ratio 0/0 is 0 and x/0 with x > 0 is +inf (`stats::ratio`).

use crate::error::{Error, Result};
use crate::stats::ratio;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Metric {
    Range,
    Cov,
}

impl Metric {
    pub fn parse(name: &str) -> Result<Metric> {
        match name {
            "range" => Ok(Metric::Range),
            "cov" => Ok(Metric::Cov),
            other => Err(Error::parameter("metric", format!("unknown metric {other:?}; choose \"range\" or \"cov\""))),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Metric::Range => "range",
            Metric::Cov => "cov",
        }
    }

    /// The error of a set of values with standard deviation `std` and mean `mean`, for a data
    /// set of range `range`.
    #[inline]
    pub fn error(&self, std: f64, mean: f64, range: f64) -> f64 {
        match self {
            Metric::Range => ratio(std, range),
            Metric::Cov => ratio(std, mean.abs()),
        }
    }
}
