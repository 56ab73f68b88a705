//! The value summaries of format version 2 (`tsp::summary`): three tables beside the others,
//! written and checked like them (one checksummed chunk each, content hash in `hashes`), and
//! the metadata field `summary` (`{"bins": K, "levels": 24}`). A version 1 store has none; its
//! tree opens without them (`Tree::summary` None).
//!
//! - `summary_place`: uint32 `[leaves, 2T - 1]`, level << 24 | first cell of each (leaf, span);
//! - `summary_counts`: uint16 `[leaves, 2T - 1, K + 1]`;
//! - `summary_deviation`: uint16 `[leaves, max(T - 1, 1), K + 1, 2]`;
//! - `summary_lines`: uint8 `[leaves, 2T - 1, 6]`.

use serde_json::{json, Map, Value};
use zarrs::array::data_type;

use super::Writable;
use super::{check_array, codec, read_json, read_table, table_builder, write_table, Location, Table, TableElement};
use super::{MAX_ARRAY_METADATA, TABLES};
use crate::error::{Error, Result};
use crate::tsp::summary::{inner_spans, Lattice, Place, Summary, LEVELS, LINES};
use crate::tsp::{SpanStats, TimeTree};

/// The format version that added the summaries.
pub const SINCE_VERSION: u64 = 2;

const PLACE: Table = Table { name: "summary_place", dims: &["leaf", "span"] };
const COUNTS: Table = Table { name: "summary_counts", dims: &["leaf", "span", "bin"] };
const DEVIATION: Table = Table { name: "summary_deviation", dims: &["leaf", "inner_span", "bin", "field"] };
const LINES_TABLE: Table = Table { name: "summary_lines", dims: &["leaf", "span", "ratio"] };
/// The summary tables, in the order `open` checks them.
pub(super) const SUMMARY_TABLES: [&Table; 4] = [&PLACE, &COUNTS, &DEVIATION, &LINES_TABLE];

impl TableElement for u16 {
    const FILL: u16 = 0;
    fn data_type() -> zarrs::array::DataType {
        data_type::uint16()
    }
}
impl TableElement for u8 {
    const FILL: u8 = 0;
    fn data_type() -> zarrs::array::DataType {
        data_type::uint8()
    }
}
impl TableElement for u32 {
    const FILL: u32 = 0;
    fn data_type() -> zarrs::array::DataType {
        data_type::uint32()
    }
}

fn shapes(summary_bins: usize, leaves: usize, time: &TimeTree) -> [Vec<u64>; 4] {
    let (spans, rows, w) = (time.len() as u64, inner_spans(time).1 as u64, summary_bins as u64 + 1);
    let leaves = leaves as u64;
    [vec![leaves, spans], vec![leaves, spans, w], vec![leaves, rows, w, 2], vec![leaves, spans, LINES as u64]]
}

/// Writes the summary tables; adds their content hashes to `hashes`.
pub(super) fn write(
    path: &Location,
    fs: &Writable,
    summary: &Summary,
    time: &TimeTree,
    hashes: &mut Map<String, Value>,
) -> Result<()> {
    let [place, counts, deviation, lines] = shapes(summary.bins, summary.leaves(), time);
    let mut put = |table: &Table, hash: u64| hashes.insert(table.name.into(), codec::hash_text(hash).into());
    put(&PLACE, write_table(path, fs, &PLACE, place, summary.place.clone())?);
    put(&COUNTS, write_table(path, fs, &COUNTS, counts, summary.counts.clone())?);
    put(&DEVIATION, write_table(path, fs, &DEVIATION, deviation, summary.deviation.clone())?);
    put(&LINES_TABLE, write_table(path, fs, &LINES_TABLE, lines, summary.lines.clone())?);
    Ok(())
}

/// The metadata field of the summaries.
pub(super) fn metadata(summary: &Summary) -> Value {
    json!({"bins": summary.bins, "levels": LEVELS})
}

/// Reads and checks the summaries of a version 2 store: the metadata field, each table's
/// array metadata and content hash (when the store records hashes), and every (leaf, span)'s
/// place against the one its statistics give.
pub(super) fn read(
    path: &Location,
    meta: &Value,
    time: &TimeTree,
    leaf_nodes: &[u32],
    stats: &[SpanStats],
    value_range: [f32; 2],
) -> Result<Summary> {
    let bad = |what: String| Error::Store(format!("{}: {what}", path));
    let field =
        meta.get("summary").ok_or_else(|| bad("the metadata of a version 2 store has no \"summary\"".into()))?;
    let bins = field.get("bins").and_then(Value::as_u64).filter(|b| (2..=256).contains(b));
    let Some(bins) = bins.map(|b| b as usize) else {
        return Err(bad(format!("metadata \"summary\" {field} must give \"bins\" from 2 to 256")));
    };
    if field.get("levels").and_then(Value::as_u64) != Some(LEVELS as u64) {
        return Err(bad(format!("metadata \"summary\" {field} must give \"levels\": {LEVELS}")));
    }
    let shapes = shapes(bins, leaf_nodes.len(), time);
    let hash = |table: &Table| -> Result<Option<u64>> {
        match meta.get("hashes") {
            None => Ok(None),
            Some(hashes) => super::table_hash(hashes, path, table.name).map(Some),
        }
    };
    for (table, shape) in SUMMARY_TABLES.iter().zip(&shapes) {
        let found = read_json(path, &format!("{}/zarr.json", table.name), MAX_ARRAY_METADATA)?;
        let builder = match table.name {
            "summary_place" => table_builder::<u32>(table, shape),
            "summary_lines" => table_builder::<u8>(table, shape),
            _ => table_builder::<u16>(table, shape),
        };
        check_array(path, table.name, &found, &builder)?;
    }
    let place: Vec<u32> = read_table(path, &PLACE, &shapes[0], hash(&PLACE)?)?;
    let counts: Vec<u16> = read_table(path, &COUNTS, &shapes[1], hash(&COUNTS)?)?;
    let deviation: Vec<u16> = read_table(path, &DEVIATION, &shapes[2], hash(&DEVIATION)?)?;
    let lines: Vec<u8> = read_table(path, &LINES_TABLE, &shapes[3], hash(&LINES_TABLE)?)?;
    // Every place must be the one the (leaf, span)'s range gives: the bins then index within
    // the lattice, and a table that disagrees with the statistics is named.
    let lattice = Lattice::new(value_range);
    let spans = time.len();
    for (leaf, &id) in leaf_nodes.iter().enumerate() {
        for s in 0..spans {
            let st = &stats[id as usize * spans + s];
            let want = if st.is_empty() { Place::default() } else { Place::of(&lattice, st.min, st.max, bins) };
            if place[leaf * spans + s] != want.pack() {
                return Err(Error::Store(format!(
                    "{}: summary_place of leaf {leaf}, span {s} is {:#x}; the statistics' range [{}, {}] gives {:#x}",
                    path.shown(&PLACE.chunk_file(2)),
                    place[leaf * spans + s],
                    st.min,
                    st.max,
                    want.pack()
                )));
            }
        }
    }
    let (inner, _) = inner_spans(time);
    Ok(Summary { bins, lattice, place, counts, deviation, lines, inner })
}

/// How many tables a store of `version` has.
pub(super) fn table_count(version: u64) -> usize {
    TABLES.len() + if version >= SINCE_VERSION { SUMMARY_TABLES.len() } else { 0 }
}
