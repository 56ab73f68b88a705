//! Where a store's files live: a folder of a file system (`Location::Dir`, a local disk or a
//! shared file system that every process of a cluster mounts), or the keys under one prefix of
//! an object store (`Location::Objects`: S3 and its kin). The core knows an object store only
//! through the small `ObjectStore` trait (get, put, delete, is it empty), which the Python
//! binding implements over an fsspec file system; so no object-store client is compiled in.
//!
//! Keys are the store's relative file names (`zarr.json`, `bricks/c/0/3/0/0/0`) in both. Reads
//! keep the bounds of `file`: never more than the format allows for a key, within a time
//! limit. Writes go through zarrs (`writable`), so a chunk has the same bytes wherever it is
//! written.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use zarrs::filesystem::FilesystemStore;
use zarrs::storage::{Bytes, OffsetBytesIterator, StorageError, StoreKey, StorePrefix, WritableStorageTraits};

use super::file::{self, ReadError};
use crate::error::{Error, Result};

/// The keys under one prefix of an object store. Errors are messages (the binding's exception
/// text); a missing key is `Ok(None)`, not an error.
pub trait ObjectStore: Send + Sync {
    /// The bytes at `key`, or at least the first `max + 1` of them (so that a value longer than
    /// `max` is known to be too long without reading all of it); None when there is no such key.
    fn get(&self, key: &str, max: u64) -> std::result::Result<Option<Vec<u8>>, String>;
    /// Stores `value` at `key` (whole: an object store has no partial writes).
    fn put(&self, key: &str, value: &[u8]) -> std::result::Result<(), String>;
    /// Removes `key`, and every key under `key/`; "" removes every key of the store.
    fn delete(&self, key: &str) -> std::result::Result<(), String>;
    /// Whether the store holds no key at all.
    fn is_empty(&self) -> std::result::Result<bool, String>;
    /// The store's address, for messages (`s3://bucket/run.tsp`).
    fn url(&self) -> String;
}

/// Where a store is.
#[derive(Clone)]
pub enum Location {
    Dir(PathBuf),
    Objects(Arc<dyn ObjectStore>),
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Location::Dir(path) => write!(f, "{}", path.display()),
            Location::Objects(store) => write!(f, "{}", store.url()),
        }
    }
}

impl std::fmt::Debug for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Location({self})")
    }
}

impl Location {
    /// The folder, for a store on a file system.
    pub fn dir(&self) -> Option<&Path> {
        match self {
            Location::Dir(path) => Some(path),
            Location::Objects(_) => None,
        }
    }

    /// A key of the store as messages name it: a file's path, or the key's URL.
    pub fn shown(&self, key: &str) -> String {
        match self {
            Location::Dir(path) => path.join(key).display().to_string(),
            Location::Objects(store) => format!("{}/{key}", store.url().trim_end_matches('/')),
        }
    }

    /// Whether anything is at the location (a folder or file; any key).
    pub fn exists(&self) -> bool {
        match self {
            Location::Dir(path) => std::fs::symlink_metadata(path).is_ok(),
            Location::Objects(store) => store.is_empty().map_or(true, |empty| !empty),
        }
    }

    /// Whether the store has `key` (a file or folder of a folder store; a key of an object
    /// store, where a folder of the same name is its `zarr.json`).
    pub fn has(&self, key: &str) -> bool {
        match self {
            Location::Dir(path) => std::fs::symlink_metadata(path.join(key)).is_ok(),
            Location::Objects(store) => {
                let probe = |k: &str| store.get(k, 0).is_ok_and(|v| v.is_some());
                probe(key) || probe(&format!("{key}/zarr.json"))
            }
        }
    }

    /// Reads `key`, at most `max` bytes, within the time limit of `file::read_timeout`: a file
    /// as `file::read` reads it (regular files only), an object by its store's `get`.
    pub(super) fn read(&self, key: &str, max: u64) -> std::result::Result<Vec<u8>, ReadError> {
        match self {
            Location::Dir(path) => file::read(&path.join(key), max),
            Location::Objects(store) => {
                let (store, key) = (store.clone(), key.to_string());
                file::timed(file::read_timeout(max), move || read_object(store.as_ref(), &key, max))?
            }
        }
    }

    /// The zarrs storage that writes the store's keys.
    pub(super) fn writable(&self) -> Result<Arc<dyn WritableStorageTraits>> {
        match self {
            Location::Dir(path) => FilesystemStore::new(path)
                .map(|s| Arc::new(s) as Arc<dyn WritableStorageTraits>)
                .map_err(|e| Error::Store(format!("{}: cannot open the store: {e}", path.display()))),
            Location::Objects(store) => Ok(Arc::new(ObjectWrites(store.clone()))),
        }
    }
}

/// An object, with the bounds of a file read.
pub(super) fn read_object(store: &dyn ObjectStore, key: &str, max: u64) -> std::result::Result<Vec<u8>, ReadError> {
    match store.get(key, max) {
        Ok(None) => Err(ReadError::Missing),
        Ok(Some(bytes)) if bytes.len() as u64 > max => Err(ReadError::TooLarge { len: bytes.len() as u64, max }),
        Ok(Some(bytes)) => Ok(bytes),
        Err(e) => Err(ReadError::Io(std::io::Error::other(e))),
    }
}

/// zarrs' writes into an `ObjectStore`.
struct ObjectWrites(Arc<dyn ObjectStore>);

impl WritableStorageTraits for ObjectWrites {
    fn set(&self, key: &StoreKey, value: Bytes) -> std::result::Result<(), StorageError> {
        self.0.put(key.as_str(), &value).map_err(StorageError::Other)
    }

    fn set_partial_many(
        &self,
        key: &StoreKey,
        _offset_values: OffsetBytesIterator,
    ) -> std::result::Result<(), StorageError> {
        Err(StorageError::Unsupported(format!("{}: an object store has no partial writes", key.as_str())))
    }

    fn erase(&self, key: &StoreKey) -> std::result::Result<(), StorageError> {
        self.0.delete(key.as_str()).map_err(StorageError::Other)
    }

    fn erase_prefix(&self, prefix: &StorePrefix) -> std::result::Result<(), StorageError> {
        self.0.delete(prefix.as_str().trim_end_matches('/')).map_err(StorageError::Other)
    }

    fn supports_set_partial(&self) -> bool {
        false
    }
}

/// An object store in memory, for tests: the keys of a map.
#[cfg(test)]
#[derive(Default)]
pub(crate) struct MemoryObjects {
    pub keys: std::sync::Mutex<std::collections::BTreeMap<String, Vec<u8>>>,
}

#[cfg(test)]
impl ObjectStore for MemoryObjects {
    fn get(&self, key: &str, max: u64) -> std::result::Result<Option<Vec<u8>>, String> {
        let keys = self.keys.lock().unwrap();
        Ok(keys.get(key).map(|v| v[..v.len().min(max as usize + 1)].to_vec()))
    }
    fn put(&self, key: &str, value: &[u8]) -> std::result::Result<(), String> {
        self.keys.lock().unwrap().insert(key.into(), value.to_vec());
        Ok(())
    }
    fn delete(&self, key: &str) -> std::result::Result<(), String> {
        let dir = format!("{key}/");
        self.keys.lock().unwrap().retain(|k, _| !(key.is_empty() || k == key || k.starts_with(&dir)));
        Ok(())
    }
    fn is_empty(&self) -> std::result::Result<bool, String> {
        Ok(self.keys.lock().unwrap().is_empty())
    }
    fn url(&self) -> String {
        "memory://test".into()
    }
}
