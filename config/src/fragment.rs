//! RON text embedded in a file — a node's entry in a graph, an inline part of a rig file —
//! parsed on its own with errors positioned in the enclosing file.

use crate::error::ParamError;
use crate::locate::line_col;
use crate::read::{from_ron_error, ron_options};
use serde::de::DeserializeOwned;
use std::path::Path;

/// A piece of RON text at byte `offset` of the file `file`, whose whole text is `src`.
#[derive(Debug, Clone, Copy)]
pub struct Fragment<'a> {
    /// The enclosing file.
    pub file: &'a Path,
    /// The enclosing file's text.
    pub src: &'a str,
    /// The fragment, leading blanks removed.
    pub text: &'a str,
    /// Byte offset of `text` in `src`.
    pub offset: usize,
}

impl<'a> Fragment<'a> {
    /// The fragment `text` of `src`; `text` must be a slice of `src` (as `ron`'s borrowed
    /// `RawValue` gives), else it is searched from `from`.
    pub fn new(file: &'a Path, src: &'a str, text: &'a str, from: usize) -> Fragment<'a> {
        let text = text.trim_start();
        let ptr = (text.as_ptr() as usize).checked_sub(src.as_ptr() as usize);
        let offset = match ptr {
            Some(o) if o + text.len() <= src.len() => o,
            _ => src
                .get(from..)
                .and_then(|s| s.find(text))
                .map_or(from, |o| from + o),
        };
        Fragment {
            file,
            src,
            text,
            offset,
        }
    }

    /// Line and column (1-based) of the fragment's start in the file.
    pub fn position(&self) -> (usize, usize) {
        line_col(self.src, self.offset)
    }

    /// An error at the fragment's start.
    pub fn error(&self, msg: impl Into<String>) -> ParamError {
        let (l, c) = self.position();
        ParamError::new(self.file, l, c, msg)
    }

    /// Moves an error positioned in the fragment's own text to its place in the file.
    pub fn shift(&self, mut e: ParamError) -> ParamError {
        let (line0, col0) = self.position();
        if e.line == 1 {
            e.column += col0 - 1;
        }
        e.line += line0 - 1;
        e.file = self.file.to_path_buf();
        e
    }

    /// Parses the fragment (the file's `ron` options), errors positioned in the file.
    pub fn parse<T: DeserializeOwned>(&self) -> Result<T, ParamError> {
        ron_options()
            .from_str(self.text)
            .map_err(|e| self.shift(from_ron_error(&e, self.file)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_are_shifted_into_the_file() {
        let src = "(\n  a: 1,\n  node: X(p: oops),\n)";
        let at = src.find("X(").unwrap();
        let f = Fragment::new(Path::new("g.ron"), src, &src[at..at + 11], 0);
        assert_eq!(f.position(), (3, 9));
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct X {
            p: f64,
        }
        let e = f.parse::<X>().unwrap_err();
        assert_eq!((e.line, e.file.to_str().unwrap()), (3, "g.ron"));
        assert!(e.column > 9, "{e}");
    }
}
