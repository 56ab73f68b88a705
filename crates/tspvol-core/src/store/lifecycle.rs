//! How a store comes to be at its path (`docs/store.md`, "Writing: the atomic protocol"). A
//! build writes into `<path>.partial-<pid>` beside the target (same folder, so the final rename
//! stays on one file system); the finished folder is opened and checked, an old store at the
//! target is renamed to `<path>.old-<pid>`, the new one is renamed into place, and only then is
//! the old one removed. So at no moment does the path hold anything but a complete store (or
//! nothing, between the two renames), and a build that fails, or is dropped, removes its
//! partial folder.
//!
//! A build killed outright leaves its folders behind. A partial folder has no root
//! `zarr.json` until its very last write, so it never opens as a store; the next build of the
//! same path removes the partial folders of processes that no longer run (and leaves those of
//! live ones, which may be building still). A build killed between the two renames leaves the
//! previous store as `<path>.old-<pid>`; the next build that puts a store in place removes such
//! folders of dead processes.
//!
//! An object store has no rename (`ObjectStaging`): a build writes at the store's own keys, and
//! the group's `zarr.json`, the key that makes a store open, is written last. An old store at
//! the same place is removed first, its `zarr.json` before everything else, so that from the
//! moment a build starts until it has written its last key nothing there opens; a build that
//! fails, or is dropped, removes what it wrote.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::storage::{Location, ObjectStore};
use crate::error::{Error, Result};

/// Where a build writes until it is done, for either kind of location.
pub(super) enum Stage {
    Dir(Staging),
    Objects(ObjectStaging),
}

impl Stage {
    pub(super) fn begin(target: &Location) -> Result<Stage> {
        match target {
            Location::Dir(path) => Staging::begin(path).map(Stage::Dir),
            Location::Objects(store) => ObjectStaging::begin(store.clone()).map(Stage::Objects),
        }
    }

    /// Where the build writes: the partial folder, or the object store itself.
    pub(super) fn partial(&self) -> Location {
        match self {
            Stage::Dir(s) => Location::Dir(s.partial().to_path_buf()),
            Stage::Objects(s) => Location::Objects(s.store.clone()),
        }
    }

    /// Checks the finished store and puts it in place; returns where it is.
    pub(super) fn commit(self) -> Result<Location> {
        match self {
            Stage::Dir(s) => s.commit().map(Location::Dir),
            Stage::Objects(s) => s.commit(),
        }
    }
}

/// A build into an object store (see the module's notes).
pub(super) struct ObjectStaging {
    store: Arc<dyn ObjectStore>,
    committed: bool,
}

impl ObjectStaging {
    /// Refuses a place that holds keys of something other than a tspvol store (or of a build
    /// of one), and removes an old store there, its `zarr.json` first.
    fn begin(store: Arc<dyn ObjectStore>) -> Result<ObjectStaging> {
        let failed = |what: &str, e: String| Error::Store(format!("{}: cannot {what}: {e}", store.url()));
        if !store.is_empty().map_err(|e| failed("list the store", e))? {
            let location = Location::Objects(store.clone());
            let root = location.read("zarr.json", 64 << 20).ok();
            let ours = root.as_deref().map_or(location.has("bricks/zarr.json"), |bytes| {
                serde_json::from_slice::<serde_json::Value>(bytes)
                    .is_ok_and(|v| v["attributes"].get("tspvol").is_some())
            });
            if !ours {
                return Err(Error::parameter(
                    "path",
                    format!("{} exists and is not a tspvol store; not overwriting it", store.url()),
                ));
            }
            store.delete("zarr.json").map_err(|e| failed("remove the old store's metadata", e))?;
            store.delete("").map_err(|e| failed("remove the old store", e))?;
        }
        Ok(ObjectStaging { store, committed: false })
    }

    /// Opens the finished store (its `zarr.json` written last); one that does not open is
    /// removed.
    fn commit(mut self) -> Result<Location> {
        let location = Location::Objects(self.store.clone());
        super::open_at(&location)?;
        self.committed = true;
        Ok(location)
    }
}

impl Drop for ObjectStaging {
    fn drop(&mut self) {
        if !self.committed {
            let _ = self.store.delete("zarr.json");
            let _ = self.store.delete("");
        }
    }
}

const PARTIAL: &str = ".partial-";
const OLD: &str = ".old-";

/// A build's partial folder and the path it will take.
pub(super) struct Staging {
    target: PathBuf,
    parent: PathBuf,
    name: String,
    partial: PathBuf,
    committed: bool,
}

impl Staging {
    /// Checks the target path and readies the partial folder's place (not the folder itself).
    pub(super) fn begin(target: &Path) -> Result<Staging> {
        let absolute = std::path::absolute(target)
            .map_err(|e| Error::parameter("path", format!("{} cannot be made absolute: {e}", target.display())))?;
        let (Some(parent), Some(name)) = (absolute.parent(), absolute.file_name().and_then(|n| n.to_str())) else {
            return Err(Error::parameter("path", format!("{} does not name a folder to write", target.display())));
        };
        refuse_other_contents(target)?;
        if !parent.is_dir() {
            return Err(Error::NotFound(format!(
                "cannot write {}: the folder {} does not exist",
                target.display(),
                parent.display()
            )));
        }
        remove_stale(parent, name, PARTIAL);
        let partial = parent.join(format!("{name}{PARTIAL}{}", std::process::id()));
        // Ours: left by an earlier build in this process that could not remove it.
        remove(&partial);
        Ok(Staging {
            target: target.to_path_buf(),
            parent: parent.to_path_buf(),
            name: name.into(),
            partial,
            committed: false,
        })
    }

    pub(super) fn partial(&self) -> &Path {
        &self.partial
    }

    /// Opens the finished partial folder (so a store that does not open never replaces
    /// anything), then moves it to the target path as described above. Returns the target.
    pub(super) fn commit(mut self) -> Result<PathBuf> {
        super::open(&self.partial)?;
        refuse_other_contents(&self.target)?;
        let moved =
            |what: &str, e: std::io::Error| Error::Store(format!("{}: cannot {what}: {e}", self.target.display()));
        let old = if std::fs::symlink_metadata(&self.target).is_ok() {
            let old = self.parent.join(format!("{}{OLD}{}", self.name, std::process::id()));
            remove(&old);
            std::fs::rename(&self.target, &old).map_err(|e| moved("move the old store aside", e))?;
            Some(old)
        } else {
            None
        };
        if let Err(e) = std::fs::rename(&self.partial, &self.target) {
            if let Some(old) = &old {
                let _ = std::fs::rename(old, &self.target);
            }
            return Err(moved("move the new store into place", e));
        }
        self.committed = true;
        if let Some(old) = old {
            remove(&old);
        }
        remove_stale(&self.parent, &self.name, OLD);
        Ok(self.target.clone())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.committed {
            remove(&self.partial);
        }
    }
}

/// Only a tspvol store or an empty folder may be replaced: anything else at `target` (a file,
/// a folder with other contents) is refused and never touched.
fn refuse_other_contents(target: &Path) -> Result<()> {
    if !target.exists() || is_store(target) || std::fs::read_dir(target).is_ok_and(|mut d| d.next().is_none()) {
        return Ok(());
    }
    Err(Error::parameter("path", format!("{} exists and is not a tspvol store; not overwriting it", target.display())))
}

/// A folder whose root `zarr.json` carries the `tspvol` attribute (complete or not: a store
/// that fails to open may still be rebuilt).
fn is_store(path: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(path.join("zarr.json")) else {
        return false;
    };
    serde_json::from_str::<serde_json::Value>(&text).is_ok_and(|v| v["attributes"].get("tspvol").is_some())
}

/// A folder that a build killed outright left beside its target: its partial folder
/// (`<name>.partial-<pid>`) or the store it moved aside (`<name>.old-<pid>`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Leftover {
    pub path: PathBuf,
    pub pid: u32,
    /// True for a moved-aside store (`.old-`), false for a partial folder.
    pub old: bool,
}

/// The leftovers of builds of `target` whose process no longer runs (never this process's).
pub fn leftovers(target: &Path) -> Vec<Leftover> {
    let Ok(absolute) = std::path::absolute(target) else {
        return Vec::new();
    };
    let (Some(parent), Some(name)) = (absolute.parent(), absolute.file_name().and_then(|n| n.to_str())) else {
        return Vec::new();
    };
    let mut found: Vec<Leftover> =
        [(PARTIAL, false), (OLD, true)].iter().flat_map(|&(marker, old)| dead(parent, name, marker, old)).collect();
    found.sort_by(|a, b| a.path.cmp(&b.path));
    found
}

/// The `<name><marker><pid>` folders in `parent` whose process no longer runs.
fn dead(parent: &Path, name: &str, marker: &str, old: bool) -> Vec<Leftover> {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return Vec::new();
    };
    let prefix = format!("{name}{marker}");
    let mut found = Vec::new();
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let Some(pid) = file_name.to_str().and_then(|n| n.strip_prefix(&prefix)) else {
            continue;
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        if pid != std::process::id() && !process_alive(pid) {
            found.push(Leftover { path: entry.path(), pid, old });
        }
    }
    found
}

/// Removes the `<name><marker><pid>` folders in `parent` whose process no longer runs.
fn remove_stale(parent: &Path, name: &str, marker: &str) {
    for leftover in dead(parent, name, marker, marker == OLD) {
        remove(&leftover.path);
    }
}

/// Removes a leftover folder (a symbolic link in its place is removed, not followed).
pub fn remove_leftover(path: &Path) -> std::io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.is_dir() => std::fs::remove_dir_all(path),
        Ok(_) => std::fs::remove_file(path),
        Err(e) => Err(e),
    }
}

fn remove(path: &Path) {
    let _ = std::fs::remove_dir_all(path);
}

/// Whether process `pid` runs (signal 0 checks without sending). When that cannot be told,
/// the process is taken to be alive, so that no folder of a running build is removed.
fn process_alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(pid) = libc::pid_t::try_from(pid) else {
            return false;
        };
        if pid == 0 {
            return false;
        }
        // SAFETY: kill with signal 0 only checks that the process exists; it touches no memory.
        let sent = unsafe { libc::kill(pid, 0) };
        sent == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;
    use crate::store::{open, StoreWriter};
    use crate::tsp::build::BuildOptions;
    use crate::volume::Grid;

    fn temp(name: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("tspvol-lifecycle-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        p
    }

    /// A pid that is not running: a child that has exited and been waited for.
    fn dead_pid() -> u32 {
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        pid
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> =
            std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    }

    fn grid() -> Grid {
        Grid::new([11, 9, 8], [1.0, 0.5, 2.0], [0.0; 3]).unwrap()
    }

    fn step(t: usize, scale: f32) -> Vec<f32> {
        (0..11 * 9 * 8).map(|i| scale * ((i * 31 + t * 7) % 19) as f32).collect()
    }

    fn write(path: &Path, steps: usize, scale: f32) -> Result<StoreWriter> {
        let mut w = StoreWriter::create(path, grid(), steps, BuildOptions { brick: 8, ..Default::default() })?;
        for t in 0..steps {
            w.write_step(t, &step(t, scale))?;
        }
        Ok(w)
    }

    fn folder(path: &Path) {
        std::fs::create_dir_all(path).unwrap();
        std::fs::write(path.join("chunk"), b"x").unwrap();
    }

    #[test]
    fn a_store_replaces_only_stores_and_empty_folders_and_cleans_up_after_dead_builds() {
        let dir = temp("replace");
        let target = dir.join("s.tsp");
        let (dead, live) = (dead_pid(), std::os::unix::process::parent_id());
        assert!(!process_alive(dead) && process_alive(live) && process_alive(std::process::id()));
        for leftover in [format!("s.tsp.partial-{dead}"), format!("s.tsp.partial-{live}"), format!("s.tsp.old-{dead}")]
        {
            folder(&dir.join(leftover));
        }
        folder(&dir.join(format!("s.tsp.old-{live}")));
        folder(&dir.join("s.tsp.partial-x"));
        folder(&dir.join(format!("other.tsp.partial-{dead}")));

        // The partial folders of dead builds go when a build starts, old stores of dead builds
        // once a store is in place; those of live processes and other names stay.
        let w = write(&target, 2, 1.0).unwrap();
        let own = format!("s.tsp.partial-{}", std::process::id());
        assert!(!dir.join(format!("s.tsp.partial-{dead}")).exists() && dir.join(&own).exists());
        assert!(dir.join(format!("s.tsp.old-{dead}")).exists());
        let (tree, _, _) = w.finish(serde_json::json!({}), &|_, _| {}).unwrap();
        let mut kept = vec![
            format!("other.tsp.partial-{dead}"),
            "s.tsp".into(),
            format!("s.tsp.old-{live}"),
            format!("s.tsp.partial-{live}"),
            "s.tsp.partial-x".into(),
        ];
        kept.sort();
        assert_eq!(names(&dir), kept);
        assert_eq!(open(&target).unwrap().0.stats, tree.stats);

        // A rebuild replaces the store; one dropped before it finishes leaves the store as it was.
        let (second, _, _) = write(&target, 3, 2.0).unwrap().finish(serde_json::json!({}), &|_, _| {}).unwrap();
        assert_eq!(names(&dir), kept);
        assert_eq!(open(&target).unwrap().0.steps, 3);
        drop(write(&target, 2, 5.0).unwrap());
        assert_eq!(names(&dir), kept);
        assert_eq!(open(&target).unwrap().0.stats, second.stats);

        // Anything else at the path is refused and left alone; an empty folder is replaced.
        let other = dir.join("notes");
        folder(&other);
        let err = StoreWriter::create(&other, grid(), 1, BuildOptions::default()).err().unwrap();
        assert!(
            matches!(&err, Error::Parameter { what: "path", .. }) && err.to_string().contains("not a tspvol store")
        );
        assert_eq!(names(&other), ["chunk"]);
        let file = dir.join("file.tsp");
        std::fs::write(&file, b"keep").unwrap();
        assert!(StoreWriter::create(&file, grid(), 1, BuildOptions::default()).is_err());
        assert_eq!(std::fs::read(&file).unwrap(), b"keep");
        let empty = dir.join("empty");
        std::fs::create_dir(&empty).unwrap();
        write(&empty, 1, 1.0).unwrap().finish(serde_json::json!({}), &|_, _| {}).unwrap();
        assert_eq!(open(&empty).unwrap().0.steps, 1);
        let missing = StoreWriter::create(&dir.join("no/such/s.tsp"), grid(), 1, BuildOptions::default());
        assert!(matches!(missing, Err(Error::NotFound(_))));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_store_that_does_not_open_replaces_nothing() {
        let dir = temp("check");
        let target = dir.join("s.tsp");
        let (first, _, _) = write(&target, 2, 1.0).unwrap().finish(serde_json::json!({}), &|_, _| {}).unwrap();
        // A finished partial folder that does not open (its bricks metadata damaged) is removed.
        let mut w = StoreWriter::create(&target, grid(), 1, BuildOptions { brick: 8, ..Default::default() }).unwrap();
        w.write_step(0, &step(0, 1.0)).unwrap();
        let dirty = target.with_file_name(format!("s.tsp.partial-{}", std::process::id()));
        assert!(dirty.is_dir());
        std::fs::write(dirty.join("bricks/zarr.json"), b"{").unwrap();
        let err = w.finish(serde_json::json!({}), &|_, _| {}).err().expect("bricks metadata is damaged");
        assert!(matches!(err, Error::Store(_)), "{err}");
        assert!(!dirty.exists());
        assert_eq!(open(&target).unwrap().0.stats, first.stats);
        assert_eq!(names(&dir), ["s.tsp"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
