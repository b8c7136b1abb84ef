//! Output stems: the path a figure or table is written under, before its extensions.
//!
//! A stem's whole file name is kept, dots included: `repeat-0.5-curves` gives
//! `repeat-0.5-curves.png`, where `Path::with_extension` would have written `repeat-0.png`.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};

/// The extensions the writers of this crate and the trainer put after a stem.
pub const WRITTEN: [&str; 5] = ["png", "svg", "csv", "md", "tex"];

/// `stem` with `.ext` appended to its whole file name.
pub fn file(stem: impl AsRef<Path>, ext: &str) -> PathBuf {
    let mut name = stem.as_ref().as_os_str().to_owned();
    name.push(".");
    name.push(ext);
    PathBuf::from(name)
}

/// [`file`] for each of `exts`, in order.
pub fn files(stem: impl AsRef<Path>, exts: &[&str]) -> Vec<PathBuf> {
    exts.iter().map(|e| file(stem.as_ref(), e)).collect()
}

/// A stem from what a user typed: one of the [`WRITTEN`] extensions at the end is taken off
/// (`--out curves.png` writes `curves.png`, `curves.svg`, …), any other dot is kept.
pub fn from_user(out: &Path) -> PathBuf {
    match out.extension().and_then(OsStr::to_str) {
        Some(e) if WRITTEN.contains(&e.to_ascii_lowercase().as_str()) => out.with_extension(""),
        _ => out.to_path_buf(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dot_in_the_stem_is_kept() {
        assert_eq!(
            file("out/repeat-0.5-curves", "png"),
            PathBuf::from("out/repeat-0.5-curves.png")
        );
        assert_eq!(file(Path::new("fig2"), "md"), PathBuf::from("fig2.md"));
        assert_eq!(file("runs.v2/fig", "svg"), PathBuf::from("runs.v2/fig.svg"));
    }

    #[test]
    fn a_written_extension_typed_by_the_user_is_taken_off() {
        assert_eq!(from_user(Path::new("curves.png")), PathBuf::from("curves"));
        assert_eq!(from_user(Path::new("a/curves.SVG")), PathBuf::from("a/curves"));
        assert_eq!(from_user(Path::new("repeat-0.5-curves")), PathBuf::from("repeat-0.5-curves"));
        assert_eq!(from_user(Path::new("v1.2")), PathBuf::from("v1.2"));
        assert_eq!(from_user(Path::new("curves")), PathBuf::from("curves"));
    }
}
