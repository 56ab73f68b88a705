//! Checking a whole store (`verify`: everything `open` checks, then every brick chunk as a
//! read checks it) and tidying what killed builds left beside it (`repair`). `tspvol verify`
//! prints what these return.

use std::path::Path;

use rayon::prelude::*;

use super::lifecycle::{leftovers, remove_leftover, Leftover};
use super::{open, BrickSource};
use crate::error::{Error, Result};

/// What `verify` found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// One line per problem, each naming the file it is about; empty for a sound store.
    pub problems: Vec<String>,
    /// Remarks that are not problems (a store written before content hashes were recorded).
    pub notes: Vec<String>,
    /// What was checked, in one line.
    pub summary: String,
}

fn leftover_line(l: &Leftover) -> String {
    let what = if l.old { "a store moved aside by a build" } else { "the partial folder of a build" };
    format!(
        "{}: {what} that was killed (process {} no longer runs); `tspvol verify --repair` removes it",
        l.path.display(),
        l.pid
    )
}

/// Checks the store at `path`: its metadata, arrays and tables (as `open` does), every brick
/// chunk (as a read does: presence, size, file type, checksum, content hash, value range), and
/// the folders that killed builds left beside it. `Error::NotFound` when nothing is at `path`.
pub fn verify(path: &Path) -> Result<Report> {
    let mut report = Report::default();
    let left = leftovers(path);
    if std::fs::symlink_metadata(path).is_err() {
        let hint = if left.iter().any(|l| l.old) {
            "; a build killed while replacing it left the previous store beside it: `tspvol verify --repair` \
             puts it back"
        } else {
            ""
        };
        return Err(Error::NotFound(format!("no tspvol store at {}{hint}", path.display())));
    }
    report.problems.extend(left.iter().map(leftover_line));
    match open(path) {
        Err(Error::NotFound(m)) => return Err(Error::NotFound(m)),
        Err(e) => {
            report.problems.push(e.to_string());
            report.summary = format!("{}: the store does not open, so its bricks were not checked", path.display());
        }
        Ok((tree, source, meta)) => {
            let (leaves, steps) = (tree.octree.leaves.len(), tree.steps);
            let bad: Vec<String> = (0..leaves * steps)
                .into_par_iter()
                .filter_map(|i| source.brick(i / steps, i % steps).err().map(|e| e.to_string()))
                .collect();
            report.problems.extend(bad);
            if !source.has_brick_hashes() {
                report.notes.push(format!(
                    "{}: written before content hashes were recorded: a brick moved to another place is found \
                     only when its value range differs; rebuilding the store records them",
                    path.display()
                ));
            }
            report.summary = format!(
                "{}: metadata, {} tables and {} brick chunks ({leaves} leaves x {steps} steps) checked",
                path.display(),
                super::summary::table_count(meta["format_version"].as_u64().unwrap_or(0)),
                leaves * steps
            );
        }
    }
    Ok(report)
}

/// Tidies what builds killed outright left beside the store at `path`: when nothing is at
/// `path` and a store moved aside by such a build opens, it is put back (the newest one); then
/// every other leftover folder of a process that no longer runs is removed. Returns one line
/// per thing done.
pub fn repair(path: &Path) -> Result<Vec<String>> {
    let mut done = Vec::new();
    let mut left = leftovers(path);
    if std::fs::symlink_metadata(path).is_err() {
        let modified = |l: &Leftover| std::fs::metadata(&l.path).and_then(|m| m.modified()).ok();
        let mut restorable: Vec<&Leftover> = left.iter().filter(|l| l.old && open(&l.path).is_ok()).collect();
        restorable.sort_by_key(|l| std::cmp::Reverse(modified(l)));
        if let Some(best) = restorable.first().map(|l| (*l).clone()) {
            std::fs::rename(&best.path, path).map_err(|e| {
                Error::Store(format!("{}: cannot put it back at {}: {e}", best.path.display(), path.display()))
            })?;
            done.push(format!(
                "restored {} from {} (moved aside by a build that was killed)",
                path.display(),
                best.path.display()
            ));
            left.retain(|l| l.path != best.path);
        }
    }
    for l in left {
        match remove_leftover(&l.path) {
            Ok(()) => {
                done.push(format!("removed {}: left by a build that was killed (process {})", l.path.display(), l.pid))
            }
            Err(e) => return Err(Error::Store(format!("{}: cannot remove it: {e}", l.path.display()))),
        }
    }
    Ok(done)
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;
    use crate::store::StoreWriter;
    use crate::tsp::build::BuildOptions;
    use crate::volume::Grid;

    fn dead_pid() -> u32 {
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        pid
    }

    fn store(path: &Path, scale: f32) {
        let grid = Grid::new([11, 9, 8], [1.0; 3], [0.0; 3]).unwrap();
        let mut w = StoreWriter::create(path, grid, 2, BuildOptions { brick: 8, ..Default::default() }).unwrap();
        for t in 0..2 {
            w.write_step(t, &(0..11 * 9 * 8).map(|i| scale * ((i + t) % 7) as f32).collect::<Vec<_>>()).unwrap();
        }
        w.finish(serde_json::json!({}), &|_, _| {}).unwrap();
    }

    #[test]
    fn verify_names_each_damaged_chunk_and_repair_restores_or_removes_leftovers() {
        let dir = std::env::temp_dir().join(format!("tspvol-verify-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.tsp");
        store(&path, 1.0);
        let report = verify(&path).unwrap();
        assert!(report.problems.is_empty() && report.notes.is_empty(), "{report:?}");
        assert!(report.summary.contains("8 brick chunks (4 leaves x 2 steps)"), "{}", report.summary);

        // Two chunks swapped, one deleted: three lines, each naming its chunk.
        let chunk = |l: usize, t: usize| path.join(format!("bricks/c/{l}/{t}/0/0/0"));
        let (a, b) = (std::fs::read(chunk(0, 0)).unwrap(), std::fs::read(chunk(1, 1)).unwrap());
        std::fs::write(chunk(0, 0), &b).unwrap();
        std::fs::write(chunk(1, 1), &a).unwrap();
        std::fs::remove_file(chunk(3, 0)).unwrap();
        let report = verify(&path).unwrap();
        assert_eq!(report.problems.len(), 3, "{report:?}");
        assert!(report.problems[0].contains("bricks/c/0/0/0/0/0") && report.problems[0].contains("content hash"));
        assert!(report.problems[1].contains("bricks/c/1/1/0/0/0"));
        assert!(report.problems[2].contains("bricks/c/3/0/0/0/0") && report.problems[2].contains("missing"));

        // A killed build's leftovers: reported, then removed; a moved-aside store with nothing at
        // the path is put back.
        std::fs::remove_dir_all(&path).unwrap();
        store(&path, 2.0);
        let dead = dead_pid();
        let old = dir.join(format!("s.tsp.old-{dead}"));
        store(&dir.join("aside.tsp"), 3.0);
        std::fs::rename(dir.join("aside.tsp"), &old).unwrap();
        let partial = dir.join(format!("s.tsp.partial-{dead}"));
        std::fs::create_dir_all(partial.join("bricks")).unwrap();
        let report = verify(&path).unwrap();
        assert_eq!(report.problems.len(), 2, "{report:?}");
        assert!(report.problems.iter().all(|p| p.contains("--repair") && p.contains(&dead.to_string())));
        std::fs::remove_dir_all(&path).unwrap();
        assert!(matches!(verify(&path), Err(Error::NotFound(m)) if m.contains("--repair")));
        let done = repair(&path).unwrap();
        assert_eq!(done.len(), 2, "{done:?}");
        assert!(done[0].starts_with("restored") && done[1].starts_with("removed"));
        assert!(!old.exists() && !partial.exists());
        assert!(verify(&path).unwrap().problems.is_empty());
        assert!(repair(&path).unwrap().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
