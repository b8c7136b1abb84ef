//! Shared helpers for the environment tests.

/// This package's directory, read at run time (cargo sets `CARGO_MANIFEST_DIR` for the tests it
/// runs) so that a test binary reused from another checkout sharing the target directory reads
/// this checkout's data; the compile-time value is the fallback.
pub fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}
