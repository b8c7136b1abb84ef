//! One process per run directory: an OS file lock on `DIR/.lock`, taken before anything in the
//! directory is read or written and held until the run ends (the OS drops it when the process
//! dies, so a killed run never leaves a stale lock).

use anyhow::{Context, bail};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::Write;
use std::path::Path;

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = ".lock";

/// The held lock of a run directory (released on drop).
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

fn open(dir: &Path) -> anyhow::Result<File> {
    let path = dir.join(LOCK_FILE);
    OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))
}

impl RunLock {
    /// Takes the lock of `dir` (which must exist), or fails at once naming the process that
    /// holds it.
    pub fn acquire(dir: &Path) -> anyhow::Result<Self> {
        let mut file = open(dir)?;
        match file.try_lock() {
            Ok(()) => {
                file.set_len(0)?;
                write!(file, "{}", std::process::id())?;
                file.flush()?;
                Ok(Self { _file: file })
            }
            Err(TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(dir.join(LOCK_FILE)).unwrap_or_default();
                let holder = holder.trim();
                let who = if holder.is_empty() {
                    "another process".to_string()
                } else {
                    format!("process {holder}")
                };
                bail!(
                    "{} is in use by {who} (another dtqn train on the same --out); wait for it \
                     to finish or stop it",
                    dir.display()
                )
            }
            Err(TryLockError::Error(e)) => {
                Err(e).with_context(|| format!("locking {}", dir.join(LOCK_FILE).display()))
            }
        }
    }

    /// Whether some process holds the lock of `dir` now.
    pub fn is_held(dir: &Path) -> bool {
        if !dir.join(LOCK_FILE).exists() {
            return false;
        }
        match open(dir) {
            Ok(f) => matches!(f.try_lock(), Err(TryLockError::WouldBlock)),
            Err(_) => false,
        }
    }
}
