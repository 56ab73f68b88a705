//! The on-disk store: a Zarr v3 group that holds the padded bricks (one chunk per leaf brick
//! per step, zstd-compressed, crc32c-checked), the octree and statistics tables, and versioned
//! metadata. Any Zarr v3 reader can read it (zarr-python reads it exactly; `docs/store.md` shows
//! how to put the field back together).
//!
//! Layout, under the group's root:
//! - `bricks`: float32 `[leaves, T, B + 3, B + 3, B + 3]` (z, y, x last), chunk
//!   `[1, 1, B + 3, B + 3, B + 3]`. Element `[l, t, k, j, i]` is voxel
//!   `(x0 - 1 + i, y0 - 1 + j, z0 - 1 + k)` of step t, for leaf l's own box `[x0, x1) ...` (ghosts
//!   beyond the grid repeat its edge); entries past a short brick's padded extent are 0.
//! - `nodes`: int64 `[N, 9]`: node, parent, leaf index (-1 for inner nodes), x0, x1, y0, y1, z0, z1.
//! - `spans`: int64 `[2T - 1, 2]`: a, b of each time span in preorder.
//! - `stats`: float64 `[N, 2T - 1, 5]`: mean, spatial error, temporal error, min, max.
//! - `padded_range`: float32 `[leaves, T, 2]`: value range of each padded brick.
//! - the group's attribute `tspvol`: format, version, shape, spacing, origin, brick, metric,
//!   dtype, value range, source, and `complete: true`, written last.
//!
//! This file holds the format (creating its arrays, writing and checking its tables and
//! metadata, `open`) and `StoreSource`, the store's bricks; beside it:
//! - `writer`: a build into a store (`StoreWriter`), step by step, one step in memory at a
//!   time, then the statistics computed by reading each leaf's bricks back;
//! - `lifecycle`: where a build writes (`<path>.partial-<pid>`) and how the finished store
//!   replaces what was at its path, atomically.

mod lifecycle;
mod writer;

pub use writer::StoreWriter;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_json::{json, Value};
use zarrs::array::{data_type, Array, ArrayBuilder, CodecOptions};
use zarrs::filesystem::FilesystemStore;

use crate::brick::{Brick, BrickSink, BrickSource, Layout, GHOST_HI, GHOST_LO};
use crate::error::{Error, Result};
use crate::tsp::octree::Node;
use crate::tsp::{Metric, Octree, SpanStats, TimeTree, Tree};
use crate::volume::Grid;

pub const FORMAT: &str = "tspvol";
pub const FORMAT_VERSION: u64 = 1;

fn store_err(path: &Path, what: impl std::fmt::Display, err: impl std::fmt::Display) -> Error {
    Error::Store(format!("{}: {what}: {err}", path.display()))
}

fn open_fs(path: &Path) -> Result<Arc<FilesystemStore>> {
    FilesystemStore::new(path).map(Arc::new).map_err(|e| store_err(path, "cannot open the store", e))
}

/// The codec chain of every array: bytes (little endian) -> zstd level 3 -> crc32c.
fn codecs() -> Vec<Arc<dyn zarrs::array::codec::api::BytesToBytesCodecTraits>> {
    vec![Arc::new(zarrs::array::codec::ZstdCodec::new(3, false)), Arc::new(zarrs::array::codec::Crc32cCodec::new())]
}

/// Side of a brick chunk: the largest padded brick.
fn chunk_side(brick: usize) -> usize {
    brick + GHOST_LO + GHOST_HI
}

/// A row of the `nodes` table: id, parent, leaf index, then lo and hi per axis.
fn node_row(id: usize, n: &Node) -> [i64; 9] {
    let box_ = [n.lo[0], n.hi[0], n.lo[1], n.hi[1], n.lo[2], n.hi[2]].map(|v| v as i64);
    [id as i64, n.parent as i64, n.leaf as i64, box_[0], box_[1], box_[2], box_[3], box_[4], box_[5]]
}

fn write_tables(path: &Path, fs: &Arc<FilesystemStore>, tree: &Tree) -> Result<()> {
    let spans = tree.time.len();
    let nodes: Vec<i64> = tree.octree.nodes.iter().enumerate().flat_map(|(id, n)| node_row(id, n)).collect();
    let span_table: Vec<i64> = tree.time.spans().iter().flat_map(|s| [s.a as i64, s.b as i64]).collect();
    let stats: Vec<f64> =
        tree.stats.iter().flat_map(|s| [s.mean, s.spatial_error, s.temporal_error, s.min, s.max]).collect();
    let ranges: Vec<f32> = tree.padded_range.iter().flatten().copied().collect();
    let n = tree.octree.nodes.len() as u64;
    let leaves = tree.octree.leaves.len() as u64;
    write_table(path, fs, "/nodes", vec![n, 9], nodes, &["node", "node_field"])?;
    write_table(path, fs, "/spans", vec![spans as u64, 2], span_table, &["span", "bound"])?;
    write_table(path, fs, "/stats", vec![n, spans as u64, 5], stats, &["node", "span", "stat"])?;
    write_table(path, fs, "/padded_range", vec![leaves, tree.steps as u64, 2], ranges, &["leaf", "t", "bound"])
}

/// Element types of the tables, each with a fill value that no table holds (a chunk equal to
/// the fill value everywhere would not be written).
trait TableElement:
    zarrs::array::Element + Copy + Send + Sync + Into<zarrs::array::builder::ArrayBuilderFillValue> + 'static
{
    const FILL: Self;
    fn data_type() -> zarrs::array::DataType;
}
impl TableElement for i64 {
    const FILL: i64 = i64::MIN;
    fn data_type() -> zarrs::array::DataType {
        data_type::int64()
    }
}
impl TableElement for f64 {
    const FILL: f64 = f64::NAN;
    fn data_type() -> zarrs::array::DataType {
        data_type::float64()
    }
}
impl TableElement for f32 {
    const FILL: f32 = f32::NAN;
    fn data_type() -> zarrs::array::DataType {
        data_type::float32()
    }
}

/// A small array stored as one checksummed chunk.
fn write_table<T: TableElement>(
    path: &Path,
    fs: &Arc<FilesystemStore>,
    name: &str,
    shape: Vec<u64>,
    values: Vec<T>,
    dims: &[&str],
) -> Result<()>
where
    Vec<T>: zarrs::array::IntoArrayBytes<'static>,
{
    let array =
        ArrayBuilder::new(shape.clone(), shape.iter().map(|&s| s.max(1)).collect::<Vec<_>>(), T::data_type(), T::FILL)
            .bytes_to_bytes_codecs(codecs())
            .dimension_names(dims.to_vec().into())
            .build(fs.clone(), name)
            .map_err(|e| store_err(path, format!("cannot create {name}"), e))?;
    array.store_metadata().map_err(|e| store_err(path, format!("cannot write {name} metadata"), e))?;
    array.store_chunk(&vec![0; shape.len()], values).map_err(|e| store_err(path, format!("cannot write {name}"), e))
}

/// The bricks of a store, one chunk per (leaf, step): read (`BrickSource`) and, while a build
/// writes the store, written (`BrickSink`).
pub struct StoreSource {
    path: PathBuf,
    bricks: Array<FilesystemStore>,
    grid: Grid,
    steps: usize,
    side: usize,
    layout: Layout,
    /// The store directory's identity when opened: a store rebuilt at the same path is another
    /// directory, whose bricks must not be mixed with this tree's statistics. None while the
    /// store is being written (it moves into place when done).
    identity: Option<(u64, u64)>,
}

fn identity(path: &Path) -> Option<(u64, u64)> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        None
    }
}

impl StoreSource {
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn check_identity(&self) -> Result<()> {
        if self.identity.is_some() && identity(&self.path) != self.identity {
            return Err(Error::Store(format!(
                "{}: the store was replaced or removed since it was opened; open it again",
                self.path.display()
            )));
        }
        Ok(())
    }

    fn check_step(&self, step: usize) -> Result<()> {
        if step >= self.steps {
            return Err(Error::StepOutOfRange { step: step as i64, steps: self.steps });
        }
        Ok(())
    }
}

/// Creates the `bricks` array of a new store and writes its metadata.
fn create_bricks(
    path: &Path,
    fs: &Arc<FilesystemStore>,
    leaves: usize,
    steps: usize,
    side: usize,
) -> Result<Array<FilesystemStore>> {
    let side = side as u64;
    let bricks = ArrayBuilder::new(
        vec![leaves as u64, steps as u64, side, side, side],
        vec![1, 1, side, side, side],
        data_type::float32(),
        // NaN, a missing voxel. A brick missing everywhere equals the fill value; it is written
        // all the same (`put`), so that an absent chunk always means a damaged store.
        f32::NAN,
    )
    .bytes_to_bytes_codecs(codecs())
    .dimension_names(["leaf", "t", "z", "y", "x"].into())
    .build(fs.clone(), "/bricks")
    .map_err(|e| store_err(path, "cannot create the bricks array", e))?;
    bricks.store_metadata().map_err(|e| store_err(path, "cannot write the bricks metadata", e))?;
    Ok(bricks)
}

impl BrickSource for StoreSource {
    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn steps(&self) -> usize {
        self.steps
    }

    fn layout(&self) -> &Layout {
        &self.layout
    }

    fn brick(&self, leaf: usize, step: usize) -> Result<(Brick, usize)> {
        let (base, dims) = self.layout.leaf(leaf)?.padded();
        self.check_step(step)?;
        let idx = [leaf as u64, step as u64, 0, 0, 0];
        let key = format!("bricks/c/{leaf}/{step}/0/0/0");
        let where_ = || format!("the brick of leaf {leaf} at step {step} (chunk {key})");
        self.check_identity()?;
        let chunk: Vec<f32> = self
            .bricks
            .retrieve_chunk_if_exists(&idx)
            .map_err(|e| store_err(&self.path, format!("{} is corrupted", where_()), e))?
            .ok_or_else(|| Error::Store(format!("{}: {} is missing", self.path.display(), where_())))?;
        // The encoded size, from the file system: reading the chunk a second time to count it
        // would double the I/O.
        let bytes_read = std::fs::metadata(self.path.join(&key)).map(|m| m.len() as usize).unwrap_or(0);
        let side = self.side;
        let mut data = vec![0.0f32; dims.iter().product()];
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                let dst = (k * dims[1] + j) * dims[0];
                let src = (k * side + j) * side;
                data[dst..dst + dims[0]].copy_from_slice(&chunk[src..src + dims[0]]);
            }
        }
        Ok((Brick { data, base: base.map(|b| b as i32), dims }, bytes_read))
    }
}

impl BrickSink for StoreSource {
    /// Writes the brick into its chunk, the padded extent first and zeros after it.
    fn put(&self, leaf: usize, step: usize, brick: Brick) -> Result<()> {
        self.check_step(step)?;
        let side = self.side;
        let mut chunk = vec![0.0f32; side * side * side];
        let [px, py, pz] = brick.dims;
        for k in 0..pz {
            for j in 0..py {
                let src = (k * py + j) * px;
                let dst = (k * side + j) * side;
                chunk[dst..dst + px].copy_from_slice(&brick.data[src..src + px]);
            }
        }
        let options = CodecOptions::default().with_store_empty_chunks(true);
        self.bricks
            .store_chunk_opt(&[leaf as u64, step as u64, 0, 0, 0], chunk, &options)
            .map_err(|e| store_err(&self.path, format!("cannot write the brick of leaf {leaf} at step {step}"), e))
    }
}

/// Writes the root group's `tspvol` attribute, `complete: true` among it: the last write of a
/// build. `attributes` (a JSON object) are merged in; the format's own fields win.
fn write_metadata(path: &Path, fs: &Arc<FilesystemStore>, tree: &Tree, attributes: Value) -> Result<()> {
    let mut meta = json!({
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "shape": [tree.steps, tree.grid.dims[2], tree.grid.dims[1], tree.grid.dims[0]],
        "spacing": tree.grid.spacing,
        "origin": tree.grid.origin,
        "brick": tree.brick,
        "metric": tree.metric.name(),
        "value_range": tree.value_range,
        "layout": "bricks[leaf, t, k, j, i] = voxel (x0 - 1 + i, y0 - 1 + j, z0 - 1 + k) of step t, \
                   with leaf = nodes[n, 2] and [x0, x1) ... = nodes[n, 3:9] for leaf nodes; see docs/store.md",
    });
    if let (Some(m), Value::Object(extra)) = (meta.as_object_mut(), attributes) {
        for (k, v) in extra {
            m.entry(k).or_insert(v);
        }
    }
    if let Some(m) = meta.as_object_mut() {
        m.insert("complete".into(), Value::Bool(true));
    }
    let mut group = zarrs::group::GroupBuilder::new()
        .build(fs.clone(), "/")
        .map_err(|e| store_err(path, "cannot create the root group", e))?;
    group.attributes_mut().insert("tspvol".into(), meta);
    group.store_metadata().map_err(|e| store_err(path, "cannot write the store metadata", e))
}

fn read_table<T: TableElement>(path: &Path, fs: &Arc<FilesystemStore>, name: &str, shape: &[u64]) -> Result<Vec<T>>
where
    Vec<T>: zarrs::array::FromArrayBytes,
{
    let array = Array::open(fs.clone(), name).map_err(|e| store_err(path, format!("cannot open {name}"), e))?;
    if array.shape() != shape {
        return Err(Error::Store(format!(
            "{}: {name} has shape {:?}, the metadata implies {shape:?}",
            path.display(),
            array.shape()
        )));
    }
    array
        .retrieve_chunk_if_exists::<Vec<T>>(&vec![0; shape.len()])
        .map_err(|e| store_err(path, format!("{name} is corrupted"), e))?
        .ok_or_else(|| Error::Store(format!("{}: {name} is missing its data", path.display())))
}

fn field<'a>(meta: &'a Value, path: &Path, key: &str) -> Result<&'a Value> {
    meta.get(key).ok_or_else(|| Error::Store(format!("{}: the metadata has no {key:?}", path.display())))
}

fn numbers<const N: usize>(meta: &Value, path: &Path, key: &str) -> Result<[f64; N]> {
    let v = field(meta, path, key)?;
    let list = v.as_array().filter(|a| a.len() == N && a.iter().all(|x| x.is_number()));
    let list =
        list.ok_or_else(|| Error::Store(format!("{}: metadata {key:?} must be {N} numbers, got {v}", path.display())))?;
    Ok(std::array::from_fn(|i| list[i].as_f64().expect("checked numbers")))
}

/// Opens a complete store: its tree and its bricks. The metadata and tables are checked
/// against each other; bricks are checked (checksum) when read.
pub fn open(path: &Path) -> Result<(Tree, StoreSource, Value)> {
    if !path.join("zarr.json").exists() {
        if path.exists() {
            return Err(Error::Store(format!(
                "{}: not a complete tspvol store (no zarr.json: an interrupted build leaves none)",
                path.display()
            )));
        }
        return Err(Error::NotFound(format!("no tspvol store at {}", path.display())));
    }
    let fs = open_fs(path)?;
    let group = zarrs::group::Group::open(fs.clone(), "/").map_err(|e| store_err(path, "cannot read zarr.json", e))?;
    let meta = group.attributes().get("tspvol").cloned().ok_or_else(|| {
        Error::Store(format!("{}: zarr.json has no \"tspvol\" attributes: not a tspvol store", path.display()))
    })?;
    if meta.get("format").and_then(Value::as_str) != Some(FORMAT) {
        return Err(Error::Store(format!("{}: metadata \"format\" is not {FORMAT:?}", path.display())));
    }
    let version = field(&meta, path, "format_version")?.as_u64().unwrap_or(0);
    if version != FORMAT_VERSION {
        return Err(Error::Store(format!(
            "{}: store format version {version}; this tspvol reads version {FORMAT_VERSION}",
            path.display()
        )));
    }
    if meta.get("complete").and_then(Value::as_bool) != Some(true) {
        return Err(Error::Store(format!("{}: the store is not marked complete", path.display())));
    }
    let shape = numbers::<4>(&meta, path, "shape")?;
    if shape.iter().any(|&s| s < 1.0 || s.fract() != 0.0) {
        return Err(Error::Store(format!("{}: metadata \"shape\" {shape:?} is not a shape", path.display())));
    }
    let (steps, dims) = (shape[0] as usize, [shape[3] as usize, shape[2] as usize, shape[1] as usize]);
    let grid = Grid::new(dims, numbers::<3>(&meta, path, "spacing")?, numbers::<3>(&meta, path, "origin")?)
        .map_err(|e| Error::Store(format!("{}: metadata: {e}", path.display())))?;
    let brick = field(&meta, path, "brick")?.as_u64().unwrap_or(0) as usize;
    let metric = Metric::parse(field(&meta, path, "metric")?.as_str().unwrap_or(""))
        .map_err(|e| Error::Store(format!("{}: metadata: {e}", path.display())))?;
    let range = numbers::<2>(&meta, path, "value_range")?;
    let octree = Octree::build(dims, brick).map_err(|e| Error::Store(format!("{}: metadata: {e}", path.display())))?;
    let time = TimeTree::new(steps);
    let (n, s, leaves) = (octree.nodes.len() as u64, time.len() as u64, octree.leaves.len() as u64);

    let nodes: Vec<i64> = read_table(path, &fs, "/nodes", &[n, 9])?;
    for (id, node) in octree.nodes.iter().enumerate() {
        let row = &nodes[id * 9..id * 9 + 9];
        let want = node_row(id, node);
        if row != want {
            return Err(Error::Store(format!(
                "{}: nodes row {id} is {row:?}, the grid and brick in the metadata give {want:?}",
                path.display()
            )));
        }
    }
    let spans: Vec<i64> = read_table(path, &fs, "/spans", &[s, 2])?;
    for (i, span) in time.spans().iter().enumerate() {
        if spans[2 * i..2 * i + 2] != [span.a as i64, span.b as i64] {
            return Err(Error::Store(format!("{}: spans row {i} does not match {steps} steps", path.display())));
        }
    }
    let stats: Vec<f64> = read_table(path, &fs, "/stats", &[n, s, 5])?;
    let ranges: Vec<f32> = read_table(path, &fs, "/padded_range", &[leaves, steps as u64, 2])?;
    let bricks = Array::open(fs.clone(), "/bricks").map_err(|e| store_err(path, "cannot open bricks", e))?;
    let side = chunk_side(brick) as u64;
    if bricks.shape() != [leaves, steps as u64, side, side, side] {
        return Err(Error::Store(format!(
            "{}: bricks has shape {:?}, the metadata implies {:?}",
            path.display(),
            bricks.shape(),
            [leaves, steps as u64, side, side, side]
        )));
    }
    // The root's statistics over the whole series hold the series' range: metadata edited
    // apart from the tables would change every `range` error and colour silently.
    let root = &stats[..5];
    if [root[3] as f32, root[4] as f32] != [range[0] as f32, range[1] as f32] {
        return Err(Error::Store(format!(
            "{}: metadata \"value_range\" {:?} disagrees with the statistics of the whole series ({}, {})",
            path.display(),
            range,
            root[3],
            root[4]
        )));
    }
    let tree = Tree {
        grid: grid.clone(),
        steps,
        brick,
        metric,
        octree,
        time,
        stats: stats
            .chunks_exact(5)
            .map(|c| SpanStats { mean: c[0], spatial_error: c[1], temporal_error: c[2], min: c[3], max: c[4] })
            .collect(),
        padded_range: ranges.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
        value_range: [range[0] as f32, range[1] as f32],
    };
    let layout = tree.octree.layout();
    let source = StoreSource {
        path: path.to_path_buf(),
        bricks,
        grid,
        steps,
        side: side as usize,
        layout,
        identity: identity(path),
    };
    Ok((tree, source, meta))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brick::StepBricks;
    use crate::tsp::build::{build, BuildOptions};
    use crate::volume::{MemorySeries, StepSource};

    fn series() -> Arc<MemorySeries> {
        let dims = [21, 10, 9];
        let steps = 4;
        let data = (0..steps * dims.iter().product::<usize>())
            .map(|i| 1.0 + ((i * 7919) % 113) as f32 * 0.01 + (i / 500) as f32 * 0.1)
            .collect();
        Arc::new(MemorySeries::new(Grid::new(dims, [1.0, 2.0, 0.5], [0.0; 3]).unwrap(), steps, data).unwrap())
    }

    fn temp(name: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("tspvol-store-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        p
    }

    fn write(path: &Path, s: &MemorySeries, options: BuildOptions) -> (Tree, StoreSource) {
        let mut w = StoreWriter::create(path, s.grid().clone(), s.steps(), options).unwrap();
        for t in 0..s.steps() {
            w.write_step(t, s.step(t)).unwrap();
        }
        let (tree, source, _) = w.finish(json!({"source": "test"}), &|_, _| {}).unwrap();
        (tree, source)
    }

    #[test]
    fn a_store_round_trips_statistics_and_bricks_exactly() {
        let s = series();
        let options = BuildOptions { brick: 8, metric: Metric::Cov };
        let path = temp("round-trip");
        let (written, _) = write(&path, &s, options);
        let (memory, _) = build(s.as_ref(), options, &|_, _| {}).unwrap();
        let (opened, source, meta) = open(&path).unwrap();
        assert_eq!(meta["source"], "test");
        assert_eq!(meta["complete"], true);
        for tree in [&written, &opened] {
            assert_eq!(tree.stats, memory.stats);
            assert_eq!(tree.padded_range, memory.padded_range);
            assert_eq!(tree.value_range, memory.value_range);
        }
        assert_eq!(source.layout(), &memory.octree.layout());
        let from_memory = StepBricks::new(s.clone(), memory.octree.layout()).unwrap();
        for leaf in 0..memory.octree.leaves.len() {
            for t in 0..s.steps() {
                let (a, bytes) = source.brick(leaf, t).unwrap();
                let (b, _) = from_memory.brick(leaf, t).unwrap();
                assert_eq!((a.data, a.base, a.dims), (b.data, b.base, b.dims));
                assert!(bytes > 0);
            }
        }
        for t in 0..s.steps() {
            assert_eq!(source.step(t).unwrap(), s.step(t));
        }
        assert!(matches!(source.brick(0, 4), Err(Error::StepOutOfRange { step: 4, steps: 4 })));
        assert!(source.brick(memory.octree.leaves.len(), 0).is_err());
        std::fs::remove_dir_all(&path).unwrap();
    }

    #[test]
    fn a_zero_field_and_a_single_step_are_stored_in_full() {
        let grid = Grid::new([9, 8, 8], [1.0; 3], [0.0; 3]).unwrap();
        let s = MemorySeries::new(grid, 1, vec![0.0; 9 * 8 * 8]).unwrap();
        let path = temp("zeros");
        let (_, source) = write(&path, &s, BuildOptions { brick: 8, metric: Metric::Range });
        assert!(source.brick(0, 0).unwrap().0.data.iter().all(|&v| v == 0.0));
        assert!(open(&path).is_ok());
        std::fs::remove_dir_all(&path).unwrap();
    }

    #[test]
    fn missing_and_corrupted_chunks_and_incomplete_stores_are_named() {
        let s = series();
        let path = temp("damage");
        let (_, source) = write(&path, &s, BuildOptions { brick: 8, metric: Metric::Range });
        let chunk = path.join("bricks/c/1/2/0/0/0");
        let mut bytes = std::fs::read(&chunk).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0xff;
        std::fs::write(&chunk, &bytes).unwrap();
        let err = source.brick(1, 2).unwrap_err().to_string();
        assert!(err.contains("leaf 1 at step 2") && err.contains("corrupted"), "{err}");
        assert!(source.step(2).unwrap_err().to_string().contains("corrupted"));
        std::fs::remove_file(&chunk).unwrap();
        let err = source.brick(1, 2).unwrap_err().to_string();
        assert!(err.contains("missing"), "{err}");
        std::fs::remove_file(path.join("stats/c/0/0/0")).unwrap();
        let err = open(&path).err().expect("a store without stats").to_string();
        assert!(err.contains("/stats"), "{err}");
        std::fs::remove_file(path.join("zarr.json")).unwrap();
        let err = open(&path).err().expect("a store without metadata").to_string();
        assert!(err.contains("not a complete tspvol store"), "{err}");
        std::fs::remove_dir_all(&path).unwrap();
        assert!(matches!(open(&path), Err(Error::NotFound(_))));
    }
}
