//! File-system calls whose errors name the path ("Permission denied" alone says nothing about
//! which file).

use anyhow::Context;
use std::fs::File;
use std::path::Path;

/// `std::fs::write`, naming the path on error.
pub fn write(path: impl AsRef<Path>, data: impl AsRef<[u8]>) -> anyhow::Result<()> {
    let path = path.as_ref();
    std::fs::write(path, data).with_context(|| format!("writing {}", path.display()))
}

/// `File::create`, naming the path on error.
pub fn create(path: impl AsRef<Path>) -> anyhow::Result<File> {
    let path = path.as_ref();
    File::create(path).with_context(|| format!("creating {}", path.display()))
}

/// Opens `path` for appending, creating it if missing, naming the path on error.
pub fn append(path: impl AsRef<Path>) -> anyhow::Result<File> {
    let path = path.as_ref();
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening {} to append", path.display()))
}

/// `std::fs::create_dir_all`, naming the path on error.
pub fn create_dir_all(path: impl AsRef<Path>) -> anyhow::Result<()> {
    let path = path.as_ref();
    std::fs::create_dir_all(path).with_context(|| format!("creating {}", path.display()))
}

/// `std::fs::remove_file`, naming the path on error.
pub fn remove_file(path: impl AsRef<Path>) -> anyhow::Result<()> {
    let path = path.as_ref();
    std::fs::remove_file(path).with_context(|| format!("removing {}", path.display()))
}

/// The kB value of the line `key:` in a Linux `/proc` file (`MemTotal` of `/proc/meminfo`,
/// `VmHWM` of `/proc/self/status`).
pub fn proc_kb(file: &str, key: &str) -> Option<f64> {
    let text = std::fs::read_to_string(file).ok()?;
    let line = text.lines().find(|l| l.strip_prefix(key).is_some_and(|r| r.starts_with(':')))?;
    line.split_whitespace().nth(1)?.parse().ok()
}
