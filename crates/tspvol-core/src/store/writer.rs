//! A build into a store: the steps come in one at a time (`write_step`, one step in memory)
//! and their padded bricks are written as chunks into the build's partial folder; `finish`
//! computes the statistics by reading each leaf's bricks back (parallel over leaves), writes
//! the tables and, last, the metadata that marks the store complete, then moves the store into
//! place (`lifecycle`) and opens it there.

use std::path::Path;
use std::sync::Arc;

use serde_json::Value;
use zarrs::filesystem::FilesystemStore;

use super::lifecycle::Staging;
use super::{chunk_side, create_bricks, open, open_fs, store_err, write_metadata, write_tables, Expected, StoreSource};
use crate::error::{Error, Result};
use crate::tsp::build::{BuildOptions, Builder, Progress};
use crate::tsp::Tree;
use crate::volume::Grid;

/// Chunk writers per store build (see `StoreWriter::writers`).
const WRITER_THREADS: usize = 8;

pub struct StoreWriter {
    staging: Staging,
    fs: Arc<FilesystemStore>,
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
        let builder = Builder::new(grid.clone(), steps, options)?;
        let staging = Staging::begin(path)?;
        let dir = staging.partial();
        std::fs::create_dir_all(dir).map_err(|e| store_err(dir, "cannot create the store directory", e))?;
        let fs = open_fs(dir)?;
        let side = chunk_side(options.brick);
        let layout = builder.layout().clone();
        let array = create_bricks(dir, &fs, layout.len(), steps, side)?;
        // The content hash of each brick is recorded as it is written; the statistics pass
        // reads every brick back and checks it against that.
        let expected =
            Expected { hashes: Some((0..layout.len() * steps).map(|_| Default::default()).collect()), ranges: None };
        let bricks = StoreSource {
            path: dir.to_path_buf(),
            bricks: Some(array),
            grid,
            steps,
            side,
            layout,
            identity: None,
            expected,
        };
        let writers = rayon::ThreadPoolBuilder::new()
            .num_threads(WRITER_THREADS.max(rayon::current_num_threads()))
            .thread_name(|i| format!("tspvol-store-writer-{i}"))
            .build()
            .map_err(|e| Error::Store(format!("cannot start the store writers: {e}")))?;
        Ok(StoreWriter { staging, fs, builder, bricks, writers, started: std::time::Instant::now() })
    }

    pub fn grid(&self) -> &Grid {
        self.builder.grid()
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
        let tree = builder.finish(&bricks, progress)?;
        let hashes = write_tables(staging.partial(), &fs, &tree, bricks.recorded_hashes())?;
        if let Value::Object(map) = &mut attributes {
            map.insert("build_seconds".into(), Value::from(started.elapsed().as_secs_f64()));
        }
        write_metadata(staging.partial(), &fs, &tree, attributes, hashes)?;
        let target = staging.commit()?;
        open(&target)
    }
}
