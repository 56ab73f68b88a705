//! A store build spread over processes (the workers of a cluster), in pieces that give the
//! same store as `StoreWriter`, chunk for chunk and statistic for statistic:
//! 1. `PartsBuild::create`, where the build is driven: checks the target, readies the place
//!    the build writes (`lifecycle`: a partial folder, or the object store itself) and writes
//!    the `bricks` array's metadata there.
//! 2. `StepWriter`, in any process that reaches that place: writes the brick chunks of the
//!    steps it is given and reports, per step, the content hash of each brick, and the value
//!    range of its steps.
//! 3. `leaf_statistics`, in any process: the statistics of some leaves over every span,
//!    reading their chunks back (each checked against its hash): the per-leaf pass of the
//!    local build (`tsp::build::leaf_statistics`), so the numbers are the same bits.
//! 4. `PartsBuild::finish`, where the build is driven: the upward merge of the leaves
//!    (`tsp::build::merge_statistics`), the tables, the metadata last, then the store is put in
//!    place as any build's is. Dropping a `PartsBuild` before that removes what was written.

use serde_json::Value;

use super::lifecycle::Stage;
use super::storage::Location;
use super::writer::{begin_bricks, brick_writer, writer_pool};
use super::{bricks_builder, chunk_side, open_at, write_metadata, write_tables, Expected, StoreSource, Writable};
use crate::brick::Layout;
use crate::error::{Error, Result};
use crate::tsp::build::{merge_statistics, BuildOptions, Builder, LeafStats};
use crate::tsp::{Octree, TimeTree, Tree};
use crate::volume::Grid;

/// A build driven from this process whose chunks and leaf statistics are made elsewhere.
pub struct PartsBuild {
    stage: Stage,
    fs: Writable,
    grid: Grid,
    steps: usize,
    options: BuildOptions,
    octree: Octree,
    started: std::time::Instant,
}

impl PartsBuild {
    /// Checks the series and the target and readies the place the parts write at (see
    /// `StoreWriter::create_at`).
    pub fn create(target: &Location, grid: Grid, steps: usize, options: BuildOptions) -> Result<PartsBuild> {
        let builder = Builder::new(grid.clone(), steps, options)?;
        let stage = Stage::begin(target)?;
        let (fs, _) = begin_bricks(&stage.partial(), builder.layout().len(), steps, options)?;
        let octree = Octree::build(grid.dims, options.brick)?;
        Ok(PartsBuild { stage, fs, grid, steps, options, octree, started: std::time::Instant::now() })
    }

    /// Where the parts write: give it to `StepWriter::new` and `leaf_statistics`.
    pub fn partial(&self) -> Location {
        self.stage.partial()
    }

    pub fn leaves(&self) -> usize {
        self.octree.leaves.len()
    }

    /// Puts the parts together: `value_ranges` are the `StepWriter::value_range`s of every
    /// writer (any number, any order), `brick_hash` the content hash of every brick,
    /// `[leaf * T + t]`, `leaves` the statistics of every leaf in leaf order. Writes the tables
    /// and the metadata (`attributes` merged in, as `StoreWriter::finish` does), puts the store
    /// in place and opens it there.
    pub fn finish(
        self,
        value_ranges: &[[f32; 2]],
        brick_hash: Vec<u64>,
        leaves: Vec<LeafStats>,
        mut attributes: Value,
    ) -> Result<(Tree, StoreSource, Value)> {
        let PartsBuild { stage, fs, grid, steps, options, octree, started } = self;
        if brick_hash.len() != octree.leaves.len() * steps {
            return Err(Error::Shape(format!(
                "{} brick hashes given, the build has {} leaves x {steps} steps",
                brick_hash.len(),
                octree.leaves.len()
            )));
        }
        let value_range =
            value_ranges.iter().fold([f32::INFINITY, f32::NEG_INFINITY], |[lo, hi], r| [lo.min(r[0]), hi.max(r[1])]);
        let tree = merge_statistics(grid, steps, octree, leaves, value_range, options)?;
        let partial = stage.partial();
        let hashes = write_tables(&partial, &fs, &tree, brick_hash)?;
        if let Value::Object(map) = &mut attributes {
            map.insert("build_seconds".into(), Value::from(started.elapsed().as_secs_f64()));
        }
        write_metadata(&partial, &fs, &tree, attributes, hashes)?;
        let target = stage.commit()?;
        open_at(&target)
    }
}

/// Writes the brick chunks of some steps of a `PartsBuild` (in any process that reaches its
/// place).
pub struct StepWriter {
    builder: Builder,
    bricks: StoreSource,
    writers: rayon::ThreadPool,
}

impl StepWriter {
    /// A writer for the build of a series of `grid` and `steps` with `options` writing at
    /// `partial` (`PartsBuild::partial`).
    pub fn new(partial: &Location, grid: Grid, steps: usize, options: BuildOptions) -> Result<StepWriter> {
        let builder = Builder::new(grid.clone(), steps, options)?;
        let layout = builder.layout().clone();
        let fs = partial.writable()?;
        let side = chunk_side(options.brick) as u64;
        // The array's metadata is the driver's to write; this only writes chunks.
        let array = bricks_builder(layout.len() as u64, steps as u64, side)
            .build(fs, "/bricks")
            .map_err(|e| super::store_err(partial, "cannot open the bricks array", e))?;
        let bricks = brick_writer(partial.clone(), array, grid, steps, options, layout);
        Ok(StepWriter { builder, bricks, writers: writer_pool()? })
    }

    /// Checks step `t`, cuts it into bricks and writes their chunks (as `StoreWriter` does);
    /// returns the content hash of each leaf's brick, in leaf order.
    pub fn write_step(&mut self, t: usize, values: &[f32]) -> Result<Vec<u64>> {
        let (builder, bricks) = (&mut self.builder, &self.bricks);
        self.writers.install(|| builder.write_step(t, values, bricks))?;
        let hashes = self.bricks.recorded_hashes();
        Ok((0..self.bricks.layout.len()).map(|leaf| hashes[leaf * self.bricks.steps + t]).collect())
    }

    /// The finite range of the steps written so far (low above high while none had a finite
    /// voxel).
    pub fn value_range(&self) -> [f32; 2] {
        self.builder.value_range()
    }
}

/// The statistics of `leaves` of a `PartsBuild` writing at `partial`, from their chunks:
/// `hashes[i * T + t]` is the content hash of leaf `leaves[i]` at step t (as the writers
/// reported it), `value_range` the whole series' (from every writer). Parallel over the
/// leaves.
pub fn leaf_statistics(
    partial: &Location,
    grid: Grid,
    steps: usize,
    options: BuildOptions,
    leaves: &[usize],
    hashes: &[u64],
    value_range: [f32; 2],
) -> Result<Vec<LeafStats>> {
    use rayon::prelude::*;
    let octree = Octree::build(grid.dims, options.brick)?;
    let layout: Layout = octree.layout();
    if hashes.len() != leaves.len() * steps {
        return Err(Error::Shape(format!("{} hashes for {} leaves of {steps} steps", hashes.len(), leaves.len())));
    }
    let recorded: Vec<std::sync::atomic::AtomicU64> = (0..layout.len() * steps).map(|_| Default::default()).collect();
    for (i, &leaf) in leaves.iter().enumerate() {
        layout.leaf(leaf)?;
        for t in 0..steps {
            recorded[leaf * steps + t].store(hashes[i * steps + t], std::sync::atomic::Ordering::Relaxed);
        }
    }
    let source = StoreSource {
        location: partial.clone(),
        bricks: None,
        grid,
        steps,
        side: chunk_side(options.brick),
        layout,
        identity: None,
        expected: Expected { hashes: Some(recorded), ranges: None },
    };
    let time = TimeTree::new(steps);
    leaves
        .par_iter()
        .map(|&leaf| crate::tsp::build::leaf_statistics(&source, leaf, options, value_range, &time))
        .collect()
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::brick::BrickSource;
    use crate::store::storage::{MemoryObjects, ObjectStore};
    use crate::store::{open, StoreWriter};
    use crate::tsp::Metric;

    fn grid() -> Grid {
        Grid::new([19, 10, 9], [1.0, 0.5, 2.0], [0.0; 3]).unwrap()
    }

    fn step(t: usize) -> Vec<f32> {
        (0..19 * 10 * 9)
            .map(|i| if i % 97 == 3 && t == 1 { f32::NAN } else { 1.0 + ((i * 31 + t * 7) % 23) as f32 * 0.1 })
            .collect()
    }

    /// Steps split over three writers, leaves over two passes, merged: the tree and every
    /// chunk file equal a one-process build's.
    fn build_in_parts(target: &Location, steps: usize, options: BuildOptions) -> Tree {
        let build = PartsBuild::create(target, grid(), steps, options).unwrap();
        let partial = build.partial();
        let leaves = build.leaves();
        let mut hashes = vec![0u64; leaves * steps];
        let mut ranges = Vec::new();
        for part in [vec![2], vec![0, 3], vec![1, 4]] {
            let mut w = StepWriter::new(&partial, grid(), steps, options).unwrap();
            for &t in part.iter().filter(|&&t| t < steps) {
                for (leaf, h) in w.write_step(t, &step(t)).unwrap().into_iter().enumerate() {
                    hashes[leaf * steps + t] = h;
                }
            }
            ranges.push(w.value_range());
        }
        let range = ranges.iter().fold([f32::INFINITY, f32::NEG_INFINITY], |[a, b], r| [a.min(r[0]), b.max(r[1])]);
        let mut stats = Vec::new();
        for part in [(0..leaves / 2).collect::<Vec<_>>(), (leaves / 2..leaves).collect()] {
            let h: Vec<u64> = part.iter().flat_map(|&l| hashes[l * steps..(l + 1) * steps].to_vec()).collect();
            let got = leaf_statistics(&partial, grid(), steps, options, &part, &h, range).unwrap();
            // Sent as numbers to another process and back.
            stats.extend(got.iter().map(|s| LeafStats::from_values(&s.to_values(), steps).unwrap()));
        }
        build.finish(&ranges, hashes, stats, serde_json::json!({"source": "parts"})).unwrap().0
    }

    fn local(path: &std::path::Path, steps: usize, options: BuildOptions) -> Tree {
        let mut w = StoreWriter::create(path, grid(), steps, options).unwrap();
        for t in 0..steps {
            w.write_step(t, &step(t)).unwrap();
        }
        w.finish(serde_json::json!({"source": "parts"}), &|_, _| {}).unwrap().0
    }

    fn files(dir: &std::path::Path, prefix: &str, out: &mut std::collections::BTreeMap<String, Vec<u8>>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let entry = entry.unwrap();
            let name = format!("{prefix}{}", entry.file_name().to_string_lossy());
            if entry.file_type().unwrap().is_dir() {
                files(&entry.path(), &format!("{name}/"), out);
            } else {
                out.insert(name, std::fs::read(entry.path()).unwrap());
            }
        }
    }

    #[test]
    fn a_build_in_parts_equals_a_local_build_in_a_folder_and_an_object_store() {
        let dir = std::env::temp_dir().join(format!("tspvol-parts-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let options = BuildOptions { brick: 8, metric: Metric::Cov };
        let want = local(&dir.join("local.tsp"), 5, options);
        let got = build_in_parts(&Location::Dir(dir.join("parts.tsp")), 5, options);
        assert_eq!(
            (&got.stats, &got.padded_range, got.value_range),
            (&want.stats, &want.padded_range, want.value_range)
        );
        let (mut a, mut b) = (Default::default(), Default::default());
        files(&dir.join("local.tsp"), "", &mut a);
        files(&dir.join("parts.tsp"), "", &mut b);
        let chunks = |m: &std::collections::BTreeMap<String, Vec<u8>>| {
            m.iter().filter(|(k, _)| k.as_str() != "zarr.json").map(|(k, v)| (k.clone(), v.clone())).collect::<Vec<_>>()
        };
        assert_eq!(chunks(&a), chunks(&b));
        assert!(a.keys().filter(|k| k.starts_with("bricks/c/")).count() > 5);

        let objects = Arc::new(MemoryObjects::default());
        let location = Location::Objects(objects.clone());
        let got = build_in_parts(&location, 5, options);
        assert_eq!(got.stats, want.stats);
        let keys = objects.keys.lock().unwrap().clone();
        assert_eq!(chunks(&keys), chunks(&a));
        let (opened, source, meta) = open_at(&location).unwrap();
        assert_eq!((opened.stats, meta["source"].clone()), (want.stats.clone(), serde_json::json!("parts")));
        let (_, local_source, _) = open(&dir.join("local.tsp")).unwrap();
        for t in 0..5 {
            let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
            assert!(bits(source.step(t).unwrap()) == bits(local_source.step(t).unwrap()), "step {t}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_object_store_build_opens_only_when_complete_and_replaces_only_stores() {
        let objects = Arc::new(MemoryObjects::default());
        let location = Location::Objects(objects.clone());
        let options = BuildOptions { brick: 8, metric: Metric::Range };
        build_in_parts(&location, 3, options);
        assert!(open_at(&location).is_ok());
        // A new build removes the old store first (its metadata before anything else), so
        // nothing opens until it is done; dropped, it leaves nothing.
        let build = PartsBuild::create(&location, grid(), 2, options).unwrap();
        assert!(open_at(&location).is_err());
        let mut w = StepWriter::new(&build.partial(), grid(), 2, options).unwrap();
        w.write_step(0, &step(0)).unwrap();
        assert!(!objects.keys.lock().unwrap().contains_key("zarr.json"));
        drop(build);
        assert!(objects.keys.lock().unwrap().is_empty(), "{:?}", objects.keys.lock().unwrap().keys());
        assert!(matches!(open_at(&location), Err(Error::NotFound(_))));
        // Keys of something else are never overwritten.
        objects.put("notes.txt", b"keep").unwrap();
        let err = PartsBuild::create(&location, grid(), 2, options).err().expect("not a store");
        assert!(err.to_string().contains("not a tspvol store"), "{err}");
        assert_eq!(objects.keys.lock().unwrap().len(), 1);
    }
}
