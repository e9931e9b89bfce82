//! Path resolution: paths written in a file are relative to that file's folder.

use std::path::{Path, PathBuf};

/// Resolves `path` against `base_dir` unless it is absolute.
pub fn resolve(base_dir: &Path, path: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        base_dir.join(path)
    }
}
