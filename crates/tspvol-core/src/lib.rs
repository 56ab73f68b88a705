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
//!
//! Beside them, used by any: `error`, `stats` and `cancel` (the token that stops long work).

pub mod brick;
pub mod cancel;
pub mod error;
pub mod render;
pub mod stats;
pub mod store;
pub mod tsp;
pub mod volume;

pub use cancel::Cancel;
pub use error::{Error, Result};

#[cfg(test)]
mod layers {
    /// Each module uses only the modules before it in `ORDER` (and `error`, `stats`).
    #[test]
    fn modules_depend_only_on_the_layers_below() {
        const ORDER: [&str; 5] = ["volume", "brick", "tsp", "store", "render"];
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        for (level, module) in ORDER.iter().enumerate() {
            let mut files = vec![root.join(module)];
            while let Some(path) = files.pop() {
                if path.is_dir() {
                    files.extend(std::fs::read_dir(&path).unwrap().map(|e| e.unwrap().path()));
                    continue;
                }
                let text = std::fs::read_to_string(&path).unwrap();
                for above in &ORDER[level + 1..] {
                    let uses = format!("crate::{above}");
                    assert!(!text.contains(&uses), "{} uses {uses}: {module} must not depend on it", path.display());
                }
            }
        }
    }
}
