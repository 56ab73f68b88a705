//! tspvol-core: fast volume rendering of time-varying fields with a time-space partitioning
//! (TSP) tree (Shen, Chiang and Ma, IEEE Visualization 1999).
//!
//! Modules in dependency order, each using only those before it:
//! - `volume`: grids, time series, trilinear sampling;
//! - `brick`: leaf bricks with ghost voxels, where they sit (`Layout`), brick sources and
//!   sinks (memory), the byte-budgeted cache;
//! - `tsp`: the octree and time tree, the build (steps -> bricks -> statistics), error metrics,
//!   traversal;
//! - `store`: the on-disk format (Zarr v3), its writer and its atomic lifecycle;
//! - `render`: camera, transfer function, ray caster, compositor, reference renderer, caches.

pub mod brick;
pub mod error;
pub mod render;
pub mod stats;
pub mod store;
pub mod tsp;
pub mod volume;

pub use error::{Error, Result};
