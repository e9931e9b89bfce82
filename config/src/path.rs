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

/// `path` with `.` and `..` folded away lexically (`graphs/../out/x.csv` → `out/x.csv`), for
/// messages; symbolic links are not followed.
pub fn clean(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other),
        }
    }
    if out.as_os_str().is_empty() {
        out.push(".");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clean_folds_dots() {
        assert_eq!(
            clean(Path::new("/a/graphs/../out/x.csv")),
            Path::new("/a/out/x.csv")
        );
        assert_eq!(clean(Path::new("./x")), Path::new("x"));
        assert_eq!(clean(Path::new("../x")), Path::new("../x"));
    }
}
