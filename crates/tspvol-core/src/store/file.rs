//! Reading one file of a store with the bounds that a file made by anyone needs:
//! - only a regular file is read: a FIFO, a device or a socket in a file's place is refused
//!   before it is opened for reading (and it is opened non-blocking, so one swapped in between
//!   cannot block the open); a symbolic link in a file's place is refused too (a build never
//!   makes one; folders, the store's own path among them, may be links);
//! - never more than the format allows for that file: its size is checked before anything is
//!   allocated for it, and the read stops past the bound (a file that grows meanwhile);
//! - within a time limit: the read runs on one of a few reader threads and the caller waits
//!   for it at most `read_timeout`, so a read that hangs (a stalled network file system) is an
//!   error and not a frozen frame. The stuck reader stays stuck; the others go on.

use std::io::Read;
use std::path::Path;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Why a file was not read.
#[derive(Debug)]
pub(super) enum ReadError {
    Missing,
    Symlink,
    /// Not a regular file: what it is.
    NotRegular(&'static str),
    TooLarge {
        len: u64,
        max: u64,
    },
    TimedOut(Duration),
    Io(std::io::Error),
}

impl std::fmt::Display for ReadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReadError::Missing => write!(f, "is missing"),
            ReadError::Symlink => write!(f, "is a symbolic link; a store's files must be regular files"),
            ReadError::NotRegular(kind) => write!(f, "is {kind}, not a regular file"),
            ReadError::TooLarge { len, max } => {
                write!(f, "is {len} bytes long, more than the {max} bytes it can be in a tspvol store")
            }
            ReadError::TimedOut(t) => write!(f, "could not be read within {} s", t.as_secs()),
            ReadError::Io(e) => write!(f, "cannot be read: {e}"),
        }
    }
}

/// How long a read of at most `max_len` bytes may take: a minute, and a second more per 8 MB
/// (a large table on a slow disk).
pub(super) fn read_timeout(max_len: u64) -> Duration {
    Duration::from_secs(60 + max_len / (8 << 20))
}

fn kind_of(t: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
        if t.is_block_device() || t.is_char_device() {
            return "a device";
        }
    }
    if t.is_dir() {
        "a folder"
    } else {
        "not a file"
    }
}

/// Reads `path`, a regular file of at most `max` bytes, on the calling thread (no time limit).
pub(super) fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>, ReadError> {
    let io = |e: std::io::Error| match e.kind() {
        std::io::ErrorKind::NotFound => ReadError::Missing,
        _ => ReadError::Io(e),
    };
    // Looked at before it is opened: opening a device can do something.
    let seen = std::fs::symlink_metadata(path).map_err(io)?;
    if seen.file_type().is_symlink() {
        return Err(ReadError::Symlink);
    }
    if !seen.file_type().is_file() {
        return Err(ReadError::NotRegular(kind_of(&seen.file_type())));
    }
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK | libc::O_NOCTTY);
    }
    let file = options.open(path).map_err(|e| {
        #[cfg(unix)]
        if e.raw_os_error() == Some(libc::ELOOP) {
            return ReadError::Symlink;
        }
        io(e)
    })?;
    // The file opened, which may have been swapped since it was looked at.
    let opened = file.metadata().map_err(ReadError::Io)?;
    if !opened.file_type().is_file() {
        return Err(ReadError::NotRegular(kind_of(&opened.file_type())));
    }
    if opened.len() > max {
        return Err(ReadError::TooLarge { len: opened.len(), max });
    }
    let mut bytes = Vec::with_capacity(opened.len() as usize);
    file.take(max + 1).read_to_end(&mut bytes).map_err(ReadError::Io)?;
    if bytes.len() as u64 > max {
        return Err(ReadError::TooLarge { len: bytes.len() as u64, max });
    }
    Ok(bytes)
}

/// Reads `path` as `read_bounded` does, within `read_timeout(max)`.
pub(super) fn read(path: &Path, max: u64) -> Result<Vec<u8>, ReadError> {
    let path = path.to_path_buf();
    timed(read_timeout(max), move || read_bounded(&path, max))?
}

type Job = Box<dyn FnOnce() + Send>;

/// Reader threads of this process (a forked child has none of its parent's threads, so it
/// starts its own).
struct Readers {
    pid: u32,
    jobs: mpsc::Sender<Job>,
}

static READERS: Mutex<Option<Readers>> = Mutex::new(None);
/// Reader threads: enough for every rendering thread and the prefetcher of a few renderers
/// on the machines tspvol runs on, and for some to be stuck.
const READER_THREADS: usize = 16;

fn start_readers() -> Option<Readers> {
    let (jobs, queue) = mpsc::channel::<Job>();
    let queue = Arc::new(Mutex::new(queue));
    let mut started = 0;
    for i in 0..READER_THREADS {
        let queue = queue.clone();
        let spawned = std::thread::Builder::new().name(format!("tspvol-store-reader-{i}")).spawn(move || loop {
            let job = match queue.lock() {
                Ok(q) => q.recv(),
                Err(_) => return,
            };
            match job {
                // A job owns its reply channel; a panic in it drops the channel and the
                // waiting caller sees that. The thread goes on.
                Ok(job) => drop(std::panic::catch_unwind(std::panic::AssertUnwindSafe(job))),
                Err(_) => return,
            }
        });
        started += spawned.is_ok() as usize;
    }
    (started > 0).then(|| Readers { pid: std::process::id(), jobs })
}

/// Runs `f` on a reader thread and waits for it at most `timeout`. Where no reader thread can
/// be started, `f` runs on the calling thread.
pub(super) fn timed<T: Send + 'static>(
    timeout: Duration,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ReadError> {
    let (reply, answer) = mpsc::sync_channel(1);
    let job: Job = Box::new(move || {
        let _ = reply.send(f());
    });
    let job = {
        let mut readers = READERS.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        if readers.as_ref().map_or(true, |r| r.pid != std::process::id()) {
            // After a fork the parent's readers are not there; their queue is left alone.
            std::mem::forget(readers.take());
            *readers = start_readers();
        }
        match readers.as_ref() {
            Some(r) => r.jobs.send(job).err().map(|e| e.0),
            None => Some(job),
        }
    };
    if let Some(job) = job {
        job();
    }
    match answer.recv_timeout(timeout) {
        Ok(v) => Ok(v),
        Err(mpsc::RecvTimeoutError::Timeout) => Err(ReadError::TimedOut(timeout)),
        Err(mpsc::RecvTimeoutError::Disconnected) => {
            Err(ReadError::Io(std::io::Error::other("the reader thread failed")))
        }
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    fn temp(name: &str) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("tspvol-file-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        p
    }

    #[test]
    fn only_regular_files_within_their_bound_are_read() {
        let dir = temp("kinds");
        let file = dir.join("f");
        std::fs::write(&file, b"12345").unwrap();
        assert_eq!(read(&file, 5).unwrap(), b"12345");
        assert!(matches!(read(&file, 4), Err(ReadError::TooLarge { len: 5, max: 4 })));
        assert!(matches!(read(&dir.join("none"), 4), Err(ReadError::Missing)));
        std::os::unix::fs::symlink(&file, dir.join("link")).unwrap();
        assert!(matches!(read(&dir.join("link"), 9), Err(ReadError::Symlink)));
        assert!(matches!(read(&dir, 9), Err(ReadError::NotRegular("a folder"))));
        let fifo = dir.join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo reads the NUL-terminated path only.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        assert!(matches!(read(&fifo, 9), Err(ReadError::NotRegular("a FIFO"))));
        assert!(matches!(read(Path::new("/dev/zero"), 9), Err(ReadError::NotRegular("a device"))));
        // A sparse file of 8 GiB is refused by its size, without reading it.
        let sparse = dir.join("sparse");
        std::fs::File::create(&sparse).unwrap().set_len(8 << 30).unwrap();
        assert!(matches!(read(&sparse, 1 << 20), Err(ReadError::TooLarge { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_read_that_hangs_is_an_error_after_its_time() {
        let started = std::time::Instant::now();
        let r = timed(Duration::from_millis(100), || std::thread::sleep(Duration::from_secs(3)));
        assert!(matches!(r, Err(ReadError::TimedOut(_))));
        assert!(started.elapsed() < Duration::from_secs(2));
        // The other readers still answer.
        assert_eq!(timed(Duration::from_secs(5), || 7).unwrap(), 7);
        assert!(matches!(
            timed(Duration::from_secs(5), || -> u8 { panic!("a reader that fails") }),
            Err(ReadError::Io(_))
        ));
        assert_eq!(timed(Duration::from_secs(5), || 8).unwrap(), 8);
    }
}
