//! tspvol-core: fast volume rendering of time-varying fields with a time-space partitioning
//! (TSP) tree (Shen, Chiang and Ma, IEEE Visualization 1999).
//!
//! - `volume`: grids, time series, trilinear sampling;
//! - `brick`: leaf bricks with ghost voxels and the byte-budgeted cache;
//! - `tsp`: tree statistics, the build, error metrics and traversal;
//! - `render`: camera, transfer function, ray caster, compositor, reference renderer.

pub mod brick;
pub mod error;
pub mod render;
pub mod stats;
pub mod tsp;
pub mod volume;

pub use error::{Error, Result};
