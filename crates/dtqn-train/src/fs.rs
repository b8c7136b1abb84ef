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
