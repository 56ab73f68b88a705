//! A build into a store: the steps come in one at a time (`write_step`, one step in memory)
//! and their padded bricks are written as chunks into the build's partial folder; `finish`
//! computes the statistics by reading each leaf's bricks back (parallel over leaves), writes
//! the tables and, last, the metadata that marks the store complete, then moves the store into
//! place (`lifecycle`) and opens it there.

use std::path::Path;

use serde_json::Value;

use super::lifecycle::Stage;
use super::storage::Location;
use super::{chunk_side, create_bricks, open_at, write_metadata, write_tables, Expected, StoreSource, Writable};
use crate::error::{Error, Result};
use crate::tsp::build::{BuildOptions, Builder, Progress};
use crate::tsp::Tree;
use crate::volume::Grid;

/// Chunk writers per store build (see `StoreWriter::writers`).
const WRITER_THREADS: usize = 8;

pub struct StoreWriter {
    staging: Stage,
    fs: Writable,
    builder: Builder,
    /// The bricks array of the partial folder, written through `BrickSink` and read back for
    /// the statistics.
    bricks: StoreSource,
    /// Threads that write chunks: the file system store syncs every chunk file before
    /// returning, so writes wait on the disk far more than on the CPU; more writers than cores
    /// keep the disk busy.
    writers: rayon::ThreadPool,
    started: std::time::Instant,
}

impl StoreWriter {
    /// Starts a build of the store at `path`: refuses a path that holds something other than
    /// a store or an empty folder, removes what killed builds left there, and creates the
    /// partial folder (see `lifecycle`). Dropping the writer before `finish` removes it.
    pub fn create(path: &Path, grid: Grid, steps: usize, options: BuildOptions) -> Result<StoreWriter> {
        StoreWriter::create_at(&Location::Dir(path.to_path_buf()), grid, steps, options)
    }

    /// Starts a build of the store at any location: a folder as `create` says, an object
    /// store as `lifecycle` says (an old store there is removed first).
    pub fn create_at(target: &Location, grid: Grid, steps: usize, options: BuildOptions) -> Result<StoreWriter> {
        let builder = Builder::new(grid.clone(), steps, options)?;
        let staging = Stage::begin(target)?;
        let (fs, array) = begin_bricks(&staging.partial(), builder.layout().len(), steps, options)?;
        let bricks = brick_writer(staging.partial(), array, grid, steps, options, builder.layout().clone());
        Ok(StoreWriter { staging, fs, builder, bricks, writers: writer_pool()?, started: std::time::Instant::now() })
    }

    pub fn grid(&self) -> &Grid {
        self.builder.grid()
    }

    /// The token that stops `write_step` and `finish` once set (`Builder::set_cancel`); a
    /// stopped `finish` drops the partial folder as any failed one does.
    pub fn set_cancel(&mut self, cancel: crate::cancel::Cancel) {
        self.builder.set_cancel(cancel);
    }

    /// Writes every brick of step `t` from the step's voxels (`nz * ny * nx`, x fastest).
    pub fn write_step(&mut self, t: usize, values: &[f32]) -> Result<()> {
        let (builder, bricks) = (&mut self.builder, &self.bricks);
        self.writers.install(|| builder.write_step(t, values, bricks))
    }

    /// Computes the statistics from the written bricks, writes the tables and the metadata
    /// (`attributes`, a JSON object, merged in, with `build_seconds`: from `create` to the
    /// tables written), moves the store into place and opens it there: the tree, its bricks and
    /// its metadata as `open` gives them.
    pub fn finish(self, mut attributes: Value, progress: Progress) -> Result<(Tree, StoreSource, Value)> {
        let StoreWriter { staging, fs, builder, bricks, writers, started } = self;
        drop(writers);
        let cancel = builder.cancel().clone();
        let tree = builder.finish(&bricks, progress)?;
        let partial = staging.partial();
        let hashes = write_tables(&partial, &fs, &tree, bricks.recorded_hashes())?;
        if let Value::Object(map) = &mut attributes {
            map.insert("build_seconds".into(), Value::from(started.elapsed().as_secs_f64()));
        }
        write_metadata(&partial, &fs, &tree, attributes, hashes)?;
        // The last moment a cancel stops the build: after the rename the new store is in place.
        cancel.check()?;
        let target = staging.commit()?;
        open_at(&target)
    }
}

/// Threads that write chunks (see `StoreWriter::writers`).
pub(super) fn writer_pool() -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(WRITER_THREADS.max(rayon::current_num_threads()))
        .thread_name(|i| format!("tspvol-store-writer-{i}"))
        .build()
        .map_err(|e| Error::Store(format!("cannot start the store writers: {e}")))
}

/// Creates the place a build writes (a partial folder) and the `bricks` array's metadata in it.
pub(super) fn begin_bricks(
    partial: &Location,
    leaves: usize,
    steps: usize,
    options: BuildOptions,
) -> Result<(Writable, zarrs::array::Array<dyn zarrs::storage::WritableStorageTraits>)> {
    if let Some(dir) = partial.dir() {
        std::fs::create_dir_all(dir).map_err(|e| super::store_err(partial, "cannot create the store directory", e))?;
    }
    let fs = partial.writable()?;
    let array = create_bricks(partial, &fs, leaves, steps, chunk_side(options.brick))?;
    Ok((fs, array))
}

/// The bricks of a build being written at `partial` through `array`: written through
/// `BrickSink`, which records the content hash of each, and read back for the statistics
/// (checked against those hashes).
pub(super) fn brick_writer(
    partial: Location,
    array: zarrs::array::Array<dyn zarrs::storage::WritableStorageTraits>,
    grid: Grid,
    steps: usize,
    options: BuildOptions,
    layout: crate::brick::Layout,
) -> StoreSource {
    let expected =
        Expected { hashes: Some((0..layout.len() * steps).map(|_| Default::default()).collect()), ranges: None };
    StoreSource {
        location: partial,
        bricks: Some(array),
        grid,
        steps,
        side: chunk_side(options.brick),
        layout,
        identity: None,
        expected,
    }
}
