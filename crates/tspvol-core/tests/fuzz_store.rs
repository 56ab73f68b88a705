//! Fuzz targets of the store's metadata parsing and chunk decoding, run by proptest: each case
//! damages a copy of a small store (its metadata files edited field by field or byte by
//! byte; a chunk's bytes flipped, cut, extended, or replaced by an arbitrary zstd frame under a
//! valid checksum, so that the decoder itself sees arbitrary input), then opens it and reads
//! every brick. A case passes when nothing panics and everything that reads equals the
//! undamaged store, value for value.
//!
//! `TSPVOL_FUZZ_CASES` sets the cases per target (default 48, what `cargo test` runs) and
//! `TSPVOL_FUZZ_SECONDS` bounds a target's time (`make fuzz` sets both); each target prints
//! its figures.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use serde_json::Value;

use tspvol_core::brick::BrickSource;
use tspvol_core::store::{open, StoreWriter};
use tspvol_core::tsp::build::BuildOptions;
use tspvol_core::volume::Grid;

const STEPS: usize = 3;

/// The undamaged store, and its bricks (leaf-major) and statistics as bits.
struct Pristine {
    path: PathBuf,
    bricks: Vec<Vec<u32>>,
    stats: Vec<u64>,
}

fn stats_bits(tree: &tspvol_core::tsp::Tree) -> Vec<u64> {
    tree.stats
        .iter()
        .flat_map(|s| [s.mean, s.spatial_error, s.temporal_error, s.min, s.max])
        .map(f64::to_bits)
        .collect()
}

fn pristine() -> &'static Pristine {
    static P: OnceLock<Pristine> = OnceLock::new();
    P.get_or_init(|| {
        let path = std::env::temp_dir().join(format!("tspvol-fuzz-pristine-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        let grid = Grid::new([19, 10, 9], [1.0, 0.5, 2.0], [0.0; 3]).unwrap();
        let mut w = StoreWriter::create(&path, grid, STEPS, BuildOptions { brick: 8, ..Default::default() }).unwrap();
        for t in 0..STEPS {
            let step: Vec<f32> = (0..19 * 10 * 9)
                .map(|i| if i % 97 == 5 { f32::NAN } else { ((i * 31 + t * 7) % 23) as f32 * 0.5 - 3.0 })
                .collect();
            w.write_step(t, &step).unwrap();
        }
        let (tree, source, _) = w.finish(serde_json::json!({"source": "fuzz"}), &|_, _| {}).unwrap();
        let bricks = (0..tree.octree.leaves.len() * STEPS)
            .map(|i| source.brick(i / STEPS, i % STEPS).unwrap().0.data.iter().map(|v| v.to_bits()).collect())
            .collect();
        Pristine { path, stats: stats_bits(&tree), bricks }
    })
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// Opens the damaged store and reads every brick: Ok(number of typed errors) when all that
/// read equals the pristine store; a difference fails the case.
fn check(path: &Path) -> Result<usize, TestCaseError> {
    let p = pristine();
    let Ok((tree, source, _)) = open(path) else {
        return Ok(1);
    };
    prop_assert_eq!(stats_bits(&tree), p.stats.clone(), "statistics differ");
    let mut errors = 0;
    for (i, expected) in p.bricks.iter().enumerate() {
        match source.brick(i / STEPS, i % STEPS) {
            Ok((brick, _)) => {
                let bits: Vec<u32> = brick.data.iter().map(|v| v.to_bits()).collect();
                prop_assert!(&bits == expected, "brick {} differs", i);
            }
            Err(_) => errors += 1,
        }
    }
    Ok(errors)
}

/// Runs `cases` cases of `strategy` through `case` within the time bound, and prints figures.
fn fuzz<S: Strategy>(name: &str, strategy: S, case: impl Fn(&Path, S::Value) -> Result<usize, TestCaseError>) {
    let cases: u32 = std::env::var("TSPVOL_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(48);
    let seconds: u64 = std::env::var("TSPVOL_FUZZ_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(600);
    let (started, deadline) = (Instant::now(), Duration::from_secs(seconds));
    let (run, found) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let mut runner = TestRunner::new(Config { cases, failure_persistence: None, ..Config::default() });
    let result = runner.run(&strategy, |value| {
        if started.elapsed() > deadline {
            return Ok(());
        }
        let n = run.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("tspvol-fuzz-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        copy_dir(&pristine().path, &dir);
        let outcome = case(&dir, value);
        let _ = std::fs::remove_dir_all(&dir);
        found.fetch_add((outcome.as_ref().is_ok_and(|&e| e > 0)) as usize, Ordering::Relaxed);
        outcome.map(|_| ())
    });
    println!(
        "fuzz {name}: {} cases in {:.1} s, {} with damage found (a typed error), findings: {}",
        run.load(Ordering::Relaxed),
        started.elapsed().as_secs_f64(),
        found.load(Ordering::Relaxed),
        if result.is_ok() { "none".to_string() } else { format!("{result:?}") }
    );
    result.unwrap();
}

/// The metadata files of the store.
const METADATA: [&str; 7] = [
    "zarr.json",
    "bricks/zarr.json",
    "nodes/zarr.json",
    "spans/zarr.json",
    "stats/zarr.json",
    "padded_range/zarr.json",
    "brick_hash/zarr.json",
];

fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        any::<i64>().prop_map(Value::from),
        any::<u64>().prop_map(Value::from),
        any::<f64>().prop_filter("finite", |f| f.is_finite()).prop_map(Value::from),
        (0u64..300).prop_map(Value::from),
        "[a-z_]{0,12}".prop_map(Value::from),
        Just(Value::from("NaN")),
        Just(Value::from("big")),
    ];
    leaf.prop_recursive(2, 8, 4, |inner| prop::collection::vec(inner, 0..5).prop_map(Value::Array))
}

/// Every place (key path) in a JSON value, and a setter for one of them.
fn places(v: &Value, prefix: Vec<Value>, out: &mut Vec<Vec<Value>>) {
    match v {
        Value::Object(m) => m.iter().for_each(|(k, x)| {
            let mut p = prefix.clone();
            p.push(Value::from(k.as_str()));
            out.push(p.clone());
            places(x, p, out);
        }),
        Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| {
            let mut p = prefix.clone();
            p.push(Value::from(i));
            out.push(p.clone());
            places(x, p, out);
        }),
        _ => {}
    }
}

fn at<'a>(v: &'a mut Value, place: &[Value]) -> &'a mut Value {
    place.iter().fold(v, |v, k| match k {
        Value::String(s) => &mut v[s.as_str()],
        k => &mut v[k.as_u64().unwrap_or(0) as usize],
    })
}

#[test]
fn fuzz_metadata_fields() {
    let strategy = (0..METADATA.len(), any::<prop::sample::Index>(), json_value(), any::<bool>());
    fuzz("metadata-fields", strategy, |dir, (file, index, value, delete)| {
        let path = dir.join(METADATA[file]);
        let mut meta: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        let mut all = Vec::new();
        places(&meta, Vec::new(), &mut all);
        let place = index.get(&all).clone();
        let (parent, last) = place.split_at(place.len() - 1);
        let parent = at(&mut meta, parent);
        match (parent, &last[0]) {
            (Value::Object(m), Value::String(k)) if delete => {
                m.remove(k);
            }
            (parent, _) => *at(parent, last) = value,
        }
        std::fs::write(&path, serde_json::to_vec(&meta).unwrap()).unwrap();
        check(dir)
    });
}

#[test]
fn fuzz_metadata_bytes() {
    let edits = prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6);
    fuzz(
        "metadata-bytes",
        (0..METADATA.len(), edits, any::<Option<prop::sample::Index>>()),
        |dir, (file, edits, cut)| {
            let path = dir.join(METADATA[file]);
            let mut bytes = std::fs::read(&path).unwrap();
            for (i, b) in edits {
                let i = i.index(bytes.len());
                bytes[i] = b;
            }
            if let Some(cut) = cut {
                bytes.truncate(cut.index(bytes.len()));
            }
            std::fs::write(&path, bytes).unwrap();
            check(dir)
        },
    );
}

/// A chunk's new content: bytes edited, cut or extended, or an arbitrary zstd frame (of
/// random bytes or of zeros of some length) under a valid crc32c.
#[derive(Clone, Debug)]
enum ChunkEdit {
    Flip(Vec<(prop::sample::Index, u8)>),
    Cut(prop::sample::Index),
    Extend(Vec<u8>),
    Frame(Vec<u8>),
    Zeros(usize),
}

fn chunk_edit() -> impl Strategy<Value = ChunkEdit> {
    prop_oneof![
        prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6).prop_map(ChunkEdit::Flip),
        any::<prop::sample::Index>().prop_map(ChunkEdit::Cut),
        prop::collection::vec(any::<u8>(), 1..64).prop_map(ChunkEdit::Extend),
        prop::collection::vec(any::<u8>(), 0..6000).prop_map(ChunkEdit::Frame),
        (0usize..200_000).prop_map(ChunkEdit::Zeros),
    ]
}

fn with_crc(mut frame: Vec<u8>) -> Vec<u8> {
    let crc = crc32c_of(&frame);
    frame.extend_from_slice(&crc.to_le_bytes());
    frame
}

/// crc32c (Castagnoli), bit by bit: the test's own, independent of the store's.
fn crc32c_of(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0x82F6_3B78 } else { crc >> 1 };
        }
    }
    !crc
}

#[test]
fn fuzz_chunks() {
    let files = || -> Vec<PathBuf> {
        let mut f: Vec<PathBuf> = (0..pristine().bricks.len())
            .map(|i| PathBuf::from(format!("bricks/c/{}/{}/0/0/0", i / STEPS, i % STEPS)))
            .collect();
        f.extend(
            ["nodes/c/0/0", "spans/c/0/0", "stats/c/0/0/0", "padded_range/c/0/0/0", "brick_hash/c/0/0"]
                .map(PathBuf::from),
        );
        f
    };
    let count = files().len();
    fuzz("chunks", (0..count, chunk_edit()), move |dir, (file, edit)| {
        let path = dir.join(&files()[file]);
        let mut bytes = std::fs::read(&path).unwrap();
        match edit {
            ChunkEdit::Flip(edits) => edits.into_iter().for_each(|(i, b)| {
                let i = i.index(bytes.len());
                bytes[i] ^= b.max(1);
            }),
            ChunkEdit::Cut(i) => bytes.truncate(i.index(bytes.len())),
            ChunkEdit::Extend(more) => bytes.extend(more),
            ChunkEdit::Frame(raw) => bytes = with_crc(zstd::bulk::compress(&raw, 1).unwrap_or(raw)),
            ChunkEdit::Zeros(n) => bytes = with_crc(zstd::bulk::compress(&vec![0u8; n], 3).unwrap()),
        }
        std::fs::write(&path, bytes).unwrap();
        check(dir)
    });
}
