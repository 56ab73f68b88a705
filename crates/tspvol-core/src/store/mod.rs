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
//! - `brick_hash`: uint64 `[leaves, T]`: the content hash of each brick chunk, decoded.
//! - the group's attribute `tspvol`: format, version, shape, spacing, origin, brick, metric,
//!   dtype, value range, source, the content hashes of the tables (`hashes`), and
//!   `complete: true`, written last.
//!
//! What is read is checked before it is used: the sizes the metadata gives against the
//! tree's limits before anything of that size is allocated, the metadata of every array
//! against what the group's metadata implies (a shape, data type, endianness, chunk grid or
//! codec that differs is refused at `open`), each table against its content hash, and each
//! brick, when read, against its checksum, its content hash (its identity: a chunk moved or
//! copied to another (leaf, step) fails) and its padded range.
//!
//! This file holds the format (creating its arrays, writing and checking its tables and
//! metadata, `open`) and `StoreSource`, the store's bricks; beside it:
//! - `codec`: the codec chain, decoding within bounded sizes, the content hash;
//! - `file`: reading a file of a store (regular files only, bounded in size and in time);
//! - `verify`: checking every chunk and table of a store, and removing (or restoring) what
//!   killed builds left beside it;
//! - `writer`: a build into a store (`StoreWriter`), step by step, one step in memory at a
//!   time, then the statistics computed by reading each leaf's bricks back;
//! - `lifecycle`: where a build writes (`<path>.partial-<pid>`) and how the finished store
//!   replaces what was at its path, atomically.

mod codec;
mod file;
mod lifecycle;
pub mod parts;
mod storage;
mod summary;
mod verify;
mod writer;

pub use storage::{Location, ObjectStore};
pub use verify::{repair, verify, Report};
pub use writer::StoreWriter;

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use serde_json::{json, Map, Value};
use zarrs::array::{data_type, Array, ArrayBuilder, ArrayMetadataV3, CodecOptions};
use zarrs::storage::WritableStorageTraits;

use crate::brick::{Brick, BrickSink, BrickSource, Layout, GHOST_HI, GHOST_LO};
use crate::error::{Error, Result};
use crate::tsp::octree::{Node, TreeSize};
use crate::tsp::{Metric, Octree, SpanStats, TimeTree, Tree};
use crate::volume::Grid;
use codec::LittleEndian;

pub const FORMAT: &str = "tspvol";
/// The format version this tspvol writes.
pub const FORMAT_VERSION: u64 = 2;
/// The format versions this tspvol reads. A new version says here what it adds (`open` reads
/// the tables of the version it finds), so that stores of the older ones keep opening:
/// - 2 adds the value summaries of the colour error (`summary.rs`).
pub const READABLE_VERSIONS: std::ops::RangeInclusive<u64> = 1..=2;

/// The largest group `zarr.json`: the metadata with a physical time per step (`MAX_STEPS` of
/// them) and a description of the input.
const MAX_GROUP_METADATA: u64 = 64 << 20;
/// The largest array `zarr.json` (a few hundred bytes when tspvol writes it).
const MAX_ARRAY_METADATA: u64 = 1 << 20;

/// An array of the store beside `bricks`: its name and dimension names. Each is one chunk, its
/// content hash recorded in the group's metadata (`hashes`).
struct Table {
    name: &'static str,
    dims: &'static [&'static str],
}

const NODES: Table = Table { name: "nodes", dims: &["node", "node_field"] };
const SPANS: Table = Table { name: "spans", dims: &["span", "bound"] };
const STATS: Table = Table { name: "stats", dims: &["node", "span", "stat"] };
const PADDED_RANGE: Table = Table { name: "padded_range", dims: &["leaf", "t", "bound"] };
/// The content hash of each brick chunk (see `codec::content_hash`), seeded with `leaf * T + t`.
const BRICK_HASH: Table = Table { name: "brick_hash", dims: &["leaf", "t"] };
/// Every table, in the order `open` checks them.
const TABLES: [&Table; 5] = [&NODES, &SPANS, &STATS, &PADDED_RANGE, &BRICK_HASH];
const BRICKS: &str = "bricks";
const BRICK_DIMS: [&str; 5] = ["leaf", "t", "z", "y", "x"];

impl Table {
    fn node(&self) -> String {
        format!("/{}", self.name)
    }

    /// The table's one chunk, relative to the store.
    fn chunk_file(&self, rank: usize) -> String {
        format!("{}/c/{}", self.name, vec!["0"; rank].join("/"))
    }
}

fn store_err(at: &Location, what: impl std::fmt::Display, err: impl std::fmt::Display) -> Error {
    Error::Store(format!("{at}: {what}: {err}"))
}

/// The zarrs storage that writes a store's keys.
type Writable = Arc<dyn WritableStorageTraits>;

/// Side of a brick chunk: the largest padded brick.
fn chunk_side(brick: usize) -> usize {
    brick + GHOST_LO + GHOST_HI
}

/// The relative file of brick chunk (leaf, step).
fn brick_file(leaf: usize, step: usize) -> String {
    format!("{BRICKS}/c/{leaf}/{step}/0/0/0")
}

/// A row of the `nodes` table: id, parent, leaf index, then lo and hi per axis.
fn node_row(id: usize, n: &Node) -> [i64; 9] {
    let box_ = [n.lo[0], n.hi[0], n.lo[1], n.hi[1], n.lo[2], n.hi[2]].map(|v| v as i64);
    [id as i64, n.parent as i64, n.leaf as i64, box_[0], box_[1], box_[2], box_[3], box_[4], box_[5]]
}

/// Writes every table; returns their content hashes by name, for the metadata.
fn write_tables(path: &Location, fs: &Writable, tree: &Tree, brick_hash: Vec<u64>) -> Result<Map<String, Value>> {
    let spans = tree.time.len() as u64;
    let nodes: Vec<i64> = tree.octree.nodes.iter().enumerate().flat_map(|(id, n)| node_row(id, n)).collect();
    let span_table: Vec<i64> = tree.time.spans().iter().flat_map(|s| [s.a as i64, s.b as i64]).collect();
    let stats: Vec<f64> =
        tree.stats.iter().flat_map(|s| [s.mean, s.spatial_error, s.temporal_error, s.min, s.max]).collect();
    let ranges: Vec<f32> = tree.padded_range.iter().flatten().copied().collect();
    let (n, leaves, steps) = (tree.octree.nodes.len() as u64, tree.octree.leaves.len() as u64, tree.steps as u64);
    let mut hashes = Map::new();
    let mut put = |table: &Table, hash: u64| hashes.insert(table.name.into(), codec::hash_text(hash).into());
    put(&NODES, write_table(path, fs, &NODES, vec![n, 9], nodes)?);
    put(&SPANS, write_table(path, fs, &SPANS, vec![spans, 2], span_table)?);
    put(&STATS, write_table(path, fs, &STATS, vec![n, spans, 5], stats)?);
    put(&PADDED_RANGE, write_table(path, fs, &PADDED_RANGE, vec![leaves, steps, 2], ranges)?);
    put(&BRICK_HASH, write_table(path, fs, &BRICK_HASH, vec![leaves, steps], brick_hash)?);
    if let Some(s) = &tree.summary {
        summary::write(path, fs, s, &tree.time, &mut hashes)?;
    }
    Ok(hashes)
}

/// Element types of the arrays, each with a fill value that no table holds in full (every
/// chunk is written all the same).
trait TableElement:
    zarrs::array::Element + LittleEndian + Copy + Send + Sync + Into<zarrs::array::builder::ArrayBuilderFillValue> + 'static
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
impl TableElement for u64 {
    const FILL: u64 = 0;
    fn data_type() -> zarrs::array::DataType {
        data_type::uint64()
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

/// How every array of a store is made: element type, shape, chunk shape, the codec chain and
/// its dimension names. `open` compares each array's metadata with the one this makes.
fn array_builder<T: TableElement>(shape: Vec<u64>, chunk: Vec<u64>, fill: T, dims: &[&str]) -> ArrayBuilder {
    let mut builder = ArrayBuilder::new(shape, chunk, T::data_type(), fill);
    builder.bytes_to_bytes_codecs(codec::codecs()).dimension_names(dims.to_vec().into());
    builder
}

fn table_builder<T: TableElement>(table: &Table, shape: &[u64]) -> ArrayBuilder {
    array_builder(shape.to_vec(), shape.iter().map(|&s| s.max(1)).collect(), T::FILL, table.dims)
}

fn bricks_builder(leaves: u64, steps: u64, side: u64) -> ArrayBuilder {
    // NaN, a missing voxel. A brick missing everywhere equals the fill value; it is written
    // all the same (`put`), so that an absent chunk always means a damaged store.
    array_builder(vec![leaves, steps, side, side, side], vec![1, 1, side, side, side], f32::NAN, &BRICK_DIMS)
}

/// Writes a table as one checksummed chunk; returns its content hash.
fn write_table<T: TableElement>(
    path: &Location,
    fs: &Writable,
    table: &Table,
    shape: Vec<u64>,
    values: Vec<T>,
) -> Result<u64>
where
    Vec<T>: zarrs::array::IntoArrayBytes<'static>,
{
    let name = table.node();
    let hash = codec::content_hash(&codec::to_le_bytes(&values), 0);
    let array = table_builder::<T>(table, &shape)
        .build(fs.clone(), &name)
        .map_err(|e| store_err(path, format!("cannot create {name}"), e))?;
    array.store_metadata().map_err(|e| store_err(path, format!("cannot write {name} metadata"), e))?;
    let options = CodecOptions::default().with_store_empty_chunks(true);
    array
        .store_chunk_opt(&vec![0; shape.len()], values, &options)
        .map_err(|e| store_err(path, format!("cannot write {name}"), e))?;
    Ok(hash)
}

/// What each brick chunk must decode to, as far as the store knows it.
struct Expected {
    /// Content hashes, `[leaf * T + t]`: from `brick_hash` once a store is opened, set by
    /// `put` while it is built. None for a store written before they were recorded.
    hashes: Option<Vec<AtomicU64>>,
    /// The padded range of each brick (`Tree::padded_range`), None while a store is built.
    ranges: Option<Vec<[f32; 2]>>,
}

/// The bricks of a store, one chunk per (leaf, step): read (`BrickSource`) and, while a build
/// writes the store, written (`BrickSink`).
pub struct StoreSource {
    location: Location,
    /// The bricks array, while a build writes it.
    bricks: Option<Array<dyn WritableStorageTraits>>,
    grid: Grid,
    steps: usize,
    side: usize,
    layout: Layout,
    /// The store directory's identity when opened: a store rebuilt at the same path is another
    /// directory, whose bricks must not be mixed with this tree's statistics. None while the
    /// store is being written (it moves into place when done).
    identity: Option<(u64, u64)>,
    expected: Expected,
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

/// The smallest and largest finite values (NaN when there is none; the input has no Inf).
fn finite_range(values: &[f32]) -> [f32; 2] {
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for &v in values {
        // Comparisons are false for NaN, so missing voxels are passed over (and this compiles
        // to vector compares and blends, three times faster here than `f32::min`).
        if v < lo {
            lo = v;
        }
        if v > hi {
            hi = v;
        }
    }
    if lo <= hi {
        [lo, hi]
    } else {
        [f32::NAN; 2]
    }
}

fn same_range(a: [f32; 2], b: [f32; 2]) -> bool {
    (0..2).all(|i| a[i] == b[i] || (a[i].is_nan() && b[i].is_nan()))
}

/// The little-endian bytes of a chunk of floats.
fn float_bytes(values: &[f32]) -> std::borrow::Cow<'_, [u8]> {
    if cfg!(target_endian = "little") {
        std::borrow::Cow::Borrowed(bytemuck::cast_slice(values))
    } else {
        std::borrow::Cow::Owned(codec::to_le_bytes(values))
    }
}

impl StoreSource {
    pub fn location(&self) -> &Location {
        &self.location
    }

    /// Whether the store has the content hashes of its bricks (stores written before they
    /// were recorded have not).
    pub fn has_brick_hashes(&self) -> bool {
        self.expected.hashes.is_some()
    }

    fn check_step(&self, step: usize) -> Result<()> {
        if step >= self.steps {
            return Err(Error::StepOutOfRange { step: step as i64, steps: self.steps });
        }
        Ok(())
    }

    /// The content hashes the writer recorded, `[leaf * T + t]`.
    fn recorded_hashes(&self) -> Vec<u64> {
        self.expected.hashes.iter().flatten().map(|h| h.load(Ordering::Relaxed)).collect()
    }

    /// Reads the encoded chunk `file` (relative to the store), of at most `max` bytes, within
    /// the time limit and only while the store is the one opened. `what` names it in errors.
    fn read_chunk(&self, file: &str, max: u64, what: &dyn Fn() -> String) -> Result<Vec<u8>> {
        let read = match &self.location {
            Location::Dir(root) => {
                let (root, full, opened) = (root.clone(), root.join(file), self.identity);
                file::timed(file::read_timeout(max), move || {
                    (opened.is_none() || identity(&root) == opened).then(|| file::read_bounded(&full, max))
                })
            }
            Location::Objects(store) => {
                let (store, key) = (store.clone(), file.to_string());
                file::timed(file::read_timeout(max), move || Some(storage::read_object(store.as_ref(), &key, max)))
            }
        };
        let damaged = |e: file::ReadError| Error::Store(format!("{}: {} {e}", self.location, what()));
        match read {
            Ok(Some(bytes)) => bytes.map_err(damaged),
            Ok(None) => Err(Error::Store(format!(
                "{}: the store was replaced or removed since it was opened; open it again",
                self.location
            ))),
            Err(e) => Err(damaged(e)),
        }
    }
}

/// Creates the `bricks` array of a new store and writes its metadata.
fn create_bricks(
    path: &Location,
    fs: &Writable,
    leaves: usize,
    steps: usize,
    side: usize,
) -> Result<Array<dyn WritableStorageTraits>> {
    let bricks = bricks_builder(leaves as u64, steps as u64, side as u64)
        .build(fs.clone(), &format!("/{BRICKS}"))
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

    /// Reads, checks and returns the padded brick of (leaf, step), with the bytes read. The
    /// chunk must be a regular file of at most the encoded size its brick can have, pass its
    /// checksum, decode to exactly one chunk, have the content hash recorded for (leaf, step)
    /// and the padded range recorded for it.
    fn brick(&self, leaf: usize, step: usize) -> Result<(Brick, usize)> {
        let (base, dims) = self.layout.leaf(leaf)?.padded();
        self.check_step(step)?;
        let file = brick_file(leaf, step);
        let what = || format!("the brick of leaf {leaf} at step {step} (chunk {file})");
        let damaged = |problem: String| Error::Store(format!("{}: {} {problem}", self.location, what()));
        let side = self.side;
        let mut chunk = vec![0.0f32; side * side * side];
        let encoded = self.read_chunk(&file, codec::max_encoded_len(chunk.len() * 4) as u64, &what)?;
        codec::decode_into(&encoded, bytemuck::cast_slice_mut(&mut chunk))
            .map_err(|e| damaged(format!("is corrupted: {e}")))?;
        let place = (leaf * self.steps + step) as u64;
        if let Some(hashes) = &self.expected.hashes {
            let (found, recorded) = (
                codec::content_hash(bytemuck::cast_slice(&chunk), place),
                hashes[place as usize].load(Ordering::Relaxed),
            );
            if found != recorded {
                return Err(damaged(format!(
                    "is not the chunk written for it: its content hash is {}, the store recorded {} \
                     (a chunk moved, copied or rewritten)",
                    codec::hash_text(found),
                    codec::hash_text(recorded)
                )));
            }
        }
        if cfg!(target_endian = "big") {
            chunk.iter_mut().for_each(|v| *v = f32::from_bits(u32::from_le(v.to_bits())));
        }
        let short = dims != [side; 3];
        if short && self.expected.hashes.is_none() && !padding_is_zero(&chunk, side, dims) {
            return Err(damaged("is not the chunk written for it: its padding is not zero".into()));
        }
        // A full brick is its chunk; a short one is the first `dims` entries of it.
        let data = if short {
            let mut data = vec![0.0f32; dims.iter().product()];
            for k in 0..dims[2] {
                for j in 0..dims[1] {
                    let dst = (k * dims[1] + j) * dims[0];
                    let src = (k * side + j) * side;
                    data[dst..dst + dims[0]].copy_from_slice(&chunk[src..src + dims[0]]);
                }
            }
            data
        } else {
            chunk
        };
        if let Some(ranges) = &self.expected.ranges {
            let (found, recorded) = (finite_range(&data), ranges[place as usize]);
            if !same_range(found, recorded) {
                return Err(damaged(format!(
                    "holds values from {} to {}, the store's padded_range table records {} to {}",
                    found[0], found[1], recorded[0], recorded[1]
                )));
            }
        }
        Ok((Brick { data, base: base.map(|b| b as i32), dims }, encoded.len()))
    }
}

/// Whether the entries of a chunk beyond its brick's padded extent `dims` are all zero, as the
/// writer leaves them.
fn padding_is_zero(chunk: &[f32], side: usize, dims: [usize; 3]) -> bool {
    chunk.chunks_exact(side).enumerate().all(|(row, values)| {
        let (k, j) = (row / side, row % side);
        let from = if k < dims[2] && j < dims[1] { dims[0] } else { 0 };
        values[from..].iter().all(|v| v.to_bits() == 0)
    })
}

impl BrickSink for StoreSource {
    /// Writes the brick into its chunk, the padded extent first and zeros after it, and
    /// records its content hash.
    fn put(&self, leaf: usize, step: usize, brick: Brick) -> Result<()> {
        self.check_step(step)?;
        let Some(bricks) = &self.bricks else {
            return Err(Error::Store(format!("{}: an opened store is not written", self.location)));
        };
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
        let place = leaf * self.steps + step;
        if let Some(slot) = self.expected.hashes.as_ref().and_then(|h| h.get(place)) {
            slot.store(codec::content_hash(&float_bytes(&chunk), place as u64), Ordering::Relaxed);
        }
        let options = CodecOptions::default().with_store_empty_chunks(true);
        bricks
            .store_chunk_opt(&[leaf as u64, step as u64, 0, 0, 0], chunk, &options)
            .map_err(|e| store_err(&self.location, format!("cannot write the brick of leaf {leaf} at step {step}"), e))
    }
}

/// Writes the root group's `tspvol` attribute, `complete: true` and the tables' `hashes` among
/// it: the last write of a build. `attributes` (a JSON object) are merged in; the format's own
/// fields win.
fn write_metadata(
    path: &Location,
    fs: &Writable,
    tree: &Tree,
    attributes: Value,
    mut hashes: Map<String, Value>,
) -> Result<()> {
    hashes.insert("algorithm".into(), codec::HASH_NAME.into());
    let mut meta = json!({
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "shape": [tree.steps, tree.grid.dims[2], tree.grid.dims[1], tree.grid.dims[0]],
        "spacing": tree.grid.spacing,
        "origin": tree.grid.origin,
        "brick": tree.brick,
        "metric": tree.metric.name(),
        "value_range": tree.value_range,
        "summary": tree.summary.as_ref().map(summary::metadata),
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
    hashes.insert("metadata".into(), codec::hash_text(metadata_hash(&meta)).into());
    if let Some(m) = meta.as_object_mut() {
        m.insert("hashes".into(), Value::Object(hashes));
    }
    let mut group = zarrs::group::GroupBuilder::new()
        .build(fs.clone(), "/")
        .map_err(|e| store_err(path, "cannot create the root group", e))?;
    group.attributes_mut().insert("tspvol".into(), meta);
    group.store_metadata().map_err(|e| store_err(path, "cannot write the store metadata", e))
}

/// JSON text with the keys of every object sorted: the same for any order a file has them in.
fn canonical(v: &Value, out: &mut String) {
    match v {
        Value::Object(map) => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String(k.clone()).to_string());
                out.push(':');
                canonical(&map[k], out);
            }
            out.push('}');
        }
        Value::Array(items) => {
            out.push('[');
            for (i, item) in items.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                canonical(item, out);
            }
            out.push(']');
        }
        scalar => out.push_str(&scalar.to_string()),
    }
}

/// The content hash of the `tspvol` attribute without its `hashes` field: every field of the
/// metadata (spacing and origin among them) is covered, so an edit of any is found.
fn metadata_hash(meta: &Value) -> u64 {
    let mut text = String::new();
    match meta {
        Value::Object(map) => {
            let mut rest = map.clone();
            rest.remove("hashes");
            canonical(&Value::Object(rest), &mut text);
        }
        other => canonical(other, &mut text),
    }
    codec::content_hash(text.as_bytes(), 0)
}

fn field<'a>(meta: &'a Value, path: &Location, key: &str) -> Result<&'a Value> {
    meta.get(key).ok_or_else(|| Error::Store(format!("{}: the metadata has no {key:?}", path)))
}

fn numbers<const N: usize>(meta: &Value, path: &Location, key: &str) -> Result<[f64; N]> {
    let v = field(meta, path, key)?;
    let list = v.as_array().filter(|a| a.len() == N && a.iter().all(|x| x.as_f64().is_some()));
    let list = list.ok_or_else(|| Error::Store(format!("{}: metadata {key:?} must be {N} numbers, got {v}", path)))?;
    Ok(std::array::from_fn(|i| list[i].as_f64().unwrap_or(f64::NAN)))
}

/// The JSON of a metadata file of the store, read within its bound.
fn read_json(path: &Location, file: &str, max: u64) -> Result<Value> {
    let full = path.shown(file);
    let bytes = path.read(file, max).map_err(|e| Error::Store(format!("{full} {e}")))?;
    serde_json::from_slice(&bytes).map_err(|e| Error::Store(format!("{full} cannot be parsed: {e}")))
}

/// The fields of an array's metadata that decide what its chunks mean; the others (its
/// attributes and dimension names) are descriptions.
const ARRAY_FIELDS: [&str; 8] =
    ["zarr_format", "node_type", "shape", "data_type", "chunk_grid", "chunk_key_encoding", "fill_value", "codecs"];

/// Checks the metadata of array `name` against what this store's metadata implies
/// (`expected`): any other shape, data type, chunk grid, fill value or codec (a big-endian
/// `bytes` codec, say) is refused.
fn check_array(path: &Location, name: &str, found: &Value, expected: &ArrayBuilder) -> Result<()> {
    let file = path.shown(&format!("{name}/zarr.json"));
    let expected: ArrayMetadataV3 =
        expected.build_metadata().map_err(|e| store_err(path, format!("cannot describe {name}"), e))?;
    let expected =
        serde_json::to_value(&expected).map_err(|e| store_err(path, format!("cannot describe {name}"), e))?;
    for key in ARRAY_FIELDS {
        let (f, e) = (found.get(key).unwrap_or(&Value::Null), expected.get(key).unwrap_or(&Value::Null));
        if f != e {
            return Err(Error::Store(format!("{}: {key:?} is {f}; a tspvol store with this metadata has {e}", file)));
        }
    }
    if found.get("storage_transformers").and_then(Value::as_array).is_some_and(|t| !t.is_empty()) {
        return Err(Error::Store(format!("{}: a tspvol store has no storage transformers", file)));
    }
    Ok(())
}

/// Reads table `table` of `shape`, checking its chunk's size, checksum and decoded size, and
/// its content hash when the store recorded one.
fn read_table<T: TableElement>(path: &Location, table: &Table, shape: &[u64], hash: Option<u64>) -> Result<Vec<T>> {
    let key = table.chunk_file(shape.len());
    let file = path.shown(&key);
    let decoded = shape.iter().product::<u64>() as usize * T::SIZE;
    let encoded =
        path.read(&key, codec::max_encoded_len(decoded) as u64).map_err(|e| Error::Store(format!("{file} {e}")))?;
    let bytes = codec::decode(&encoded, decoded).map_err(|e| Error::Store(format!("{} is corrupted: {e}", file)))?;
    if let Some(recorded) = hash {
        let found = codec::content_hash(&bytes, 0);
        if found != recorded {
            return Err(Error::Store(format!(
                "{} was rewritten: its content hash is {}, zarr.json records {}",
                file,
                codec::hash_text(found),
                codec::hash_text(recorded)
            )));
        }
    }
    Ok(codec::from_le_bytes(&bytes))
}

/// The content hashes that the metadata records (`hashes`): of the metadata itself, then of
/// each table in `TABLES` order. None for a store written before they were recorded.
fn recorded_hashes(meta: &Value, path: &Location) -> Result<Option<(u64, Vec<u64>)>> {
    let Some(hashes) = meta.get("hashes") else {
        if path.has(BRICK_HASH.name) {
            return Err(Error::Store(format!(
                "{}: zarr.json records no \"hashes\", but the store has a {} table: the metadata was edited",
                path, BRICK_HASH.name
            )));
        }
        return Ok(None);
    };
    if hashes.get("algorithm").and_then(Value::as_str) != Some(codec::HASH_NAME) {
        return Err(Error::Store(format!(
            "{}: metadata \"hashes\" must name the algorithm {:?}",
            path,
            codec::HASH_NAME
        )));
    }
    let tables = TABLES.iter().map(|t| table_hash(hashes, path, t.name)).collect::<Result<Vec<u64>>>()?;
    Ok(Some((table_hash(hashes, path, "metadata")?, tables)))
}

/// The content hash that the metadata's `hashes` record for `name`.
fn table_hash(hashes: &Value, path: &Location, name: &str) -> Result<u64> {
    let text = hashes.get(name).and_then(Value::as_str).unwrap_or("");
    u64::from_str_radix(text, 16)
        .ok()
        .filter(|_| text.len() == 16 && text.bytes().all(|b| b.is_ascii_hexdigit()))
        .ok_or_else(|| {
            Error::Store(format!("{}: metadata \"hashes\" has no hash of {name} (16 hexadecimal digits)", path))
        })
}

/// A positive integer no larger than `max` from the metadata (JSON numbers such as 1e300 or
/// 2.5 are refused, not rounded).
fn count(v: &Value, max: u64) -> Option<usize> {
    v.as_u64().filter(|&n| (1..=max).contains(&n)).map(|n| n as usize)
}

/// Opens a complete store: its tree and its bricks. Everything read is checked before it
/// sizes an allocation or is used: the metadata against the format and the tree's limits, the
/// arrays' metadata against what it implies, the tables against their hashes and each other;
/// bricks are checked when read (`StoreSource::brick`).
pub fn open(path: &Path) -> Result<(Tree, StoreSource, Value)> {
    open_at(&Location::Dir(path.to_path_buf()))
}

/// Opens a complete store at any location (see `open`).
pub fn open_at(path: &Location) -> Result<(Tree, StoreSource, Value)> {
    if !path.exists() {
        return Err(Error::NotFound(format!("no tspvol store at {}", path)));
    }
    let root = match read_json(path, "zarr.json", MAX_GROUP_METADATA) {
        Err(_) if !path.has("zarr.json") => {
            return Err(Error::Store(format!(
                "{}: not a complete tspvol store (no zarr.json: an interrupted build leaves none)",
                path
            )))
        }
        r => r?,
    };
    if root.get("zarr_format") != Some(&json!(3)) || root.get("node_type") != Some(&json!("group")) {
        return Err(Error::Store(format!("{}: zarr.json is not the metadata of a Zarr v3 group", path)));
    }
    let meta =
        root.get("attributes").and_then(|a| a.get("tspvol")).cloned().ok_or_else(|| {
            Error::Store(format!("{}: zarr.json has no \"tspvol\" attributes: not a tspvol store", path))
        })?;
    if meta.get("format").and_then(Value::as_str) != Some(FORMAT) {
        return Err(Error::Store(format!("{}: metadata \"format\" is not {FORMAT:?}", path)));
    }
    let version = field(&meta, path, "format_version")?.as_u64().unwrap_or(0);
    if !READABLE_VERSIONS.contains(&version) {
        return Err(Error::Store(format!(
            "{}: store format version {version}; this tspvol reads versions {} to {}",
            path,
            READABLE_VERSIONS.start(),
            READABLE_VERSIONS.end()
        )));
    }
    if meta.get("complete").and_then(Value::as_bool) != Some(true) {
        return Err(Error::Store(format!("{}: the store is not marked complete", path)));
    }
    let metadata_err = |e: Error| Error::Store(format!("{}: metadata: {e}", path));
    let shape = field(&meta, path, "shape")?;
    let shape: Vec<usize> = shape
        .as_array()
        .filter(|s| s.len() == 4)
        .and_then(|s| s.iter().map(|v| count(v, u32::MAX as u64)).collect::<Option<Vec<_>>>())
        .ok_or_else(|| Error::Store(format!("{}: metadata \"shape\" {shape} is not a shape", path)))?;
    let (steps, dims) = (shape[0], [shape[3], shape[2], shape[1]]);
    let grid = Grid::new(dims, numbers::<3>(&meta, path, "spacing")?, numbers::<3>(&meta, path, "origin")?)
        .map_err(metadata_err)?;
    let brick = count(field(&meta, path, "brick")?, 1 << 16).unwrap_or(0);
    let metric = Metric::parse(field(&meta, path, "metric")?.as_str().unwrap_or("")).map_err(metadata_err)?;
    // A series whose every voxel is missing has no range: NaN, which JSON writes as null.
    let range = match field(&meta, path, "value_range")? {
        Value::Array(a) if a.len() == 2 && a.iter().all(Value::is_null) => [f64::NAN; 2],
        _ => numbers::<2>(&meta, path, "value_range")?,
    };
    let hashes = recorded_hashes(&meta, path)?;
    // The sizes the metadata gives, within the tree's limits, before anything of those sizes
    // is allocated; then the arrays' own metadata must agree with them.
    let size = TreeSize::check(dims, brick, steps).map_err(metadata_err)?;
    let (leaves, spans, steps_u) = (size.leaves as u64, size.spans as u64, steps as u64);
    let side = chunk_side(brick) as u64;
    let nodes_meta = read_json(path, &format!("{}/zarr.json", NODES.name), MAX_ARRAY_METADATA)?;
    let n = nodes_meta["shape"][0].as_u64().unwrap_or(0);
    if !(leaves..=size.max_nodes as u64).contains(&n) {
        return Err(Error::Store(format!(
            "{}: nodes has {n} rows; the metadata's shape and brick give {leaves} leaves, so {leaves} to {} nodes",
            path.shown("nodes/zarr.json"),
            size.max_nodes
        )));
    }
    let shapes: [(&Table, Vec<u64>); 5] = [
        (&NODES, vec![n, 9]),
        (&SPANS, vec![spans, 2]),
        (&STATS, vec![n, spans, 5]),
        (&PADDED_RANGE, vec![leaves, steps_u, 2]),
        (&BRICK_HASH, vec![leaves, steps_u]),
    ];
    for (table, shape) in &shapes {
        if table.name == BRICK_HASH.name && hashes.is_none() {
            continue;
        }
        let found = if table.name == NODES.name {
            nodes_meta.clone()
        } else {
            read_json(path, &format!("{}/zarr.json", table.name), MAX_ARRAY_METADATA)?
        };
        let builder = match table.name {
            "nodes" | "spans" => table_builder::<i64>(table, shape),
            "stats" => table_builder::<f64>(table, shape),
            "padded_range" => table_builder::<f32>(table, shape),
            _ => table_builder::<u64>(table, shape),
        };
        check_array(path, table.name, &found, &builder)?;
    }
    let bricks_meta = read_json(path, &format!("{BRICKS}/zarr.json"), MAX_ARRAY_METADATA)?;
    check_array(path, BRICKS, &bricks_meta, &bricks_builder(leaves, steps_u, side))?;

    let octree = Octree::build(dims, brick).map_err(metadata_err)?;
    if octree.nodes.len() as u64 != n {
        return Err(Error::Store(format!(
            "{}: nodes has {n} rows, the grid and brick in the metadata give {} nodes",
            path.shown("nodes/zarr.json"),
            octree.nodes.len()
        )));
    }
    let time = TimeTree::new(steps);
    let hash = |i: usize| hashes.as_ref().map(|h| h.1[i]);
    let nodes: Vec<i64> = read_table(path, &NODES, &shapes[0].1, hash(0))?;
    for (id, node) in octree.nodes.iter().enumerate() {
        let row = &nodes[id * 9..id * 9 + 9];
        let want = node_row(id, node);
        if row != want {
            return Err(Error::Store(format!(
                "{}: nodes row {id} is {row:?}, the grid and brick in the metadata give {want:?}",
                path
            )));
        }
    }
    let span_rows: Vec<i64> = read_table(path, &SPANS, &shapes[1].1, hash(1))?;
    for (i, span) in time.spans().iter().enumerate() {
        if span_rows[2 * i..2 * i + 2] != [span.a as i64, span.b as i64] {
            return Err(Error::Store(format!("{}: spans row {i} does not match {steps} steps", path)));
        }
    }
    let stats: Vec<f64> = read_table(path, &STATS, &shapes[2].1, hash(2))?;
    let ranges: Vec<f32> = read_table(path, &PADDED_RANGE, &shapes[3].1, hash(3))?;
    let brick_hash: Option<Vec<u64>> =
        hashes.as_ref().map(|_| read_table(path, &BRICK_HASH, &shapes[4].1, hash(4))).transpose()?;
    // The root's statistics over the whole series hold the series' range: metadata edited
    // apart from the tables would change every `range` error and colour silently.
    let root = &stats[..5];
    if [root[3] as f32, root[4] as f32] != [range[0] as f32, range[1] as f32]
        && !(range.iter().chain(&root[3..5]).all(|v| v.is_nan()))
    {
        return Err(Error::Store(format!(
            "{}: metadata \"value_range\" {:?} disagrees with the statistics of the whole series ({}, {})",
            path, range, root[3], root[4]
        )));
    }
    let stats: Vec<SpanStats> = stats
        .chunks_exact(5)
        .map(|c| SpanStats { mean: c[0], spatial_error: c[1], temporal_error: c[2], min: c[3], max: c[4] })
        .collect();
    let padded_range: Vec<[f32; 2]> = ranges.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
    // A brick's padded range holds its own voxels' range (the leaf's statistics over [t, t]).
    for (leaf, &id) in octree.leaves.iter().enumerate() {
        for t in 0..steps {
            let own = stats[id as usize * time.len() + time.leaf_of(t)];
            let [lo, hi] = padded_range[leaf * steps + t];
            if !own.min.is_nan() && !(lo as f64 <= own.min && hi as f64 >= own.max) {
                return Err(Error::Store(format!(
                    "{}: padded_range of leaf {leaf} at step {t} is [{lo}, {hi}], which does not hold the leaf's \
                     own values [{}, {}] (stats)",
                    path.shown(&PADDED_RANGE.chunk_file(3)),
                    own.min,
                    own.max
                )));
            }
        }
    }
    let summary = if version >= summary::SINCE_VERSION {
        let range = [range[0] as f32, range[1] as f32];
        Some(summary::read(path, &meta, &time, &octree.leaves, &stats, range)?)
    } else {
        None
    };
    // Last, so that the checks above name what an edit broke when they can: any other edit of
    // the metadata (spacing, origin, times, ...) is found here.
    if let Some((recorded, _)) = &hashes {
        let found = metadata_hash(&meta);
        if found != *recorded {
            return Err(Error::Store(format!(
                "{}: the \"tspvol\" metadata was edited after the store was built: its content hash is {}, \
                 \"hashes\" records {}",
                path.shown("zarr.json"),
                codec::hash_text(found),
                codec::hash_text(*recorded)
            )));
        }
    }
    let tree = Tree {
        grid: grid.clone(),
        steps,
        brick,
        metric,
        octree,
        time,
        stats,
        padded_range: padded_range.clone(),
        value_range: [range[0] as f32, range[1] as f32],
        summary,
    };
    let layout = tree.octree.layout();
    let source = StoreSource {
        location: path.clone(),
        bricks: None,
        grid,
        steps,
        side: side as usize,
        layout,
        identity: path.dir().and_then(identity),
        expected: Expected {
            hashes: brick_hash.map(|h| h.into_iter().map(AtomicU64::new).collect()),
            ranges: Some(padded_range),
        },
    };
    Ok((tree, source, meta))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::brick::StepBricks;
    use crate::tsp::build::{build, BuildOptions};
    use crate::volume::{MemorySeries, StepSource};
    use std::path::PathBuf;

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
    fn a_series_of_missing_voxels_only_round_trips() {
        let s = series();
        let nothing = vec![f32::NAN; s.steps() * s.grid().voxels()];
        let s = Arc::new(MemorySeries::new(s.grid().clone(), s.steps(), nothing).unwrap());
        let options = BuildOptions { brick: 8, metric: Metric::Range };
        let path = temp("all-missing");
        let (written, _) = write(&path, &s, options);
        let (opened, _, _) = open(&path).unwrap();
        assert!(opened.value_range.iter().all(|v| v.is_nan()));
        assert!(opened.stats.iter().all(|st| st.is_empty()));
        let bits = |t: &Tree| {
            t.stats
                .iter()
                .map(|st| [st.mean, st.spatial_error, st.temporal_error].map(f64::to_bits))
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&opened), bits(&written));
        std::fs::remove_dir_all(&path).unwrap();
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
            assert_eq!(tree.summary, memory.summary);
        }
        assert_eq!(meta["format_version"], 2);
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
    fn a_version_1_store_opens_without_summaries() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/store_v1.tsp");
        let (tree, source, meta) = open(&path).unwrap();
        assert_eq!(meta["format_version"], 1);
        assert!(tree.summary.is_none());
        assert_eq!((tree.steps, tree.grid.dims), (5, [13, 11, 9]));
        assert!(source.brick(0, 4).is_ok());
        let table = crate::tsp::colour::ColourTable::new(Arc::new(|_| [0.0; 4]), tree.value_range, &[]);
        let err = crate::tsp::colour::ColourErrors::new(Arc::new(tree), table).err().expect("no summaries").to_string();
        assert!(err.contains("format version 1") && err.contains("rebuild"), "{err}");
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
