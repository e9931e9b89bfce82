//! Positions in RON text: byte offset → line and column, a dotted field path (`actuator.j`)
//! → the position of its key, and a [`Locator`] that positions errors at keys and string
//! literals of a file. One scanner ([`scan`]) serves them all: it skips comments and knows
//! strings, so a `name:` inside a comment or a string is never taken for a key.

use crate::error::ParamError;
use std::path::Path;

/// Line and column (1-based) of byte offset `offset` in `src`.
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let before = &src[..offset.min(src.len())];
    let line = 1 + before.matches('\n').count();
    let col = 1 + before.rsplit('\n').next().map_or(0, |l| l.chars().count());
    (line, col)
}

/// What the scanner found in RON text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Token<'a> {
    /// A key followed by `:` — an identifier (`rate_hz:`) or a string (`"rig":`, `quoted`).
    Key {
        /// The key without quotes.
        name: &'a str,
        /// Byte offset of its first character (the quote for a string key).
        offset: usize,
        /// Bracket depth it sits at (1 inside the outermost `(`).
        depth: usize,
        /// Whether it was written as a string.
        quoted: bool,
    },
    /// A string literal (not a key), without quotes.
    Str {
        /// The text between the quotes, escapes left as written.
        text: &'a str,
        /// Byte offset of the opening quote.
        offset: usize,
    },
    /// An opening `(`, `[` or `{`.
    Open {
        /// Byte offset.
        offset: usize,
        /// Depth after it.
        depth: usize,
    },
    /// A closing `)`, `]` or `}`.
    Close {
        /// Byte offset.
        offset: usize,
        /// Depth after it.
        depth: usize,
    },
}

/// Scans RON text into keys, string literals and brackets, skipping comments.
pub fn scan(src: &str) -> Vec<Token<'_>> {
    let b = src.as_bytes();
    let mut out = Vec::new();
    let mut depth = 0usize;
    let mut i = 0;
    // Offset just past the next non-blank byte after `from`, if it is a single `:`.
    let colon_after = |from: usize| {
        let mut j = from;
        while j < b.len() && b[j].is_ascii_whitespace() {
            j += 1;
        }
        j < b.len() && b[j] == b':' && !(j + 1 < b.len() && b[j + 1] == b':')
    };
    while i < b.len() {
        match b[i] {
            b'/' if i + 1 < b.len() && b[i + 1] == b'/' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'/' if i + 1 < b.len() && b[i + 1] == b'*' => {
                i += 2;
                while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                    i += 1;
                }
                i += 2;
            }
            b'"' => {
                let start = i;
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    if b[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
                let end = i.min(b.len());
                i += 1;
                let text = &src[start + 1..end];
                if colon_after(i.min(b.len())) {
                    out.push(Token::Key {
                        name: text,
                        offset: start,
                        depth,
                        quoted: true,
                    });
                } else {
                    out.push(Token::Str {
                        text,
                        offset: start,
                    });
                }
            }
            b'(' | b'[' | b'{' => {
                depth += 1;
                out.push(Token::Open { offset: i, depth });
                i += 1;
            }
            b')' | b']' | b'}' => {
                depth = depth.saturating_sub(1);
                out.push(Token::Close { offset: i, depth });
                i += 1;
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let start = i;
                while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                    i += 1;
                }
                if colon_after(i) {
                    out.push(Token::Key {
                        name: &src[start..i],
                        offset: start,
                        depth,
                        quoted: false,
                    });
                }
            }
            _ => i += 1,
        }
    }
    out
}

/// The first key that appears twice in the same scope: `(name, first offset, second
/// offset)`. Serde's maps keep the last value of a repeated key without a word, so every
/// file is checked for this before it is parsed.
pub fn duplicate_key(src: &str) -> Option<(String, usize, usize)> {
    let mut scopes: Vec<Vec<(&str, bool, usize)>> = vec![Vec::new()];
    for t in scan(src) {
        match t {
            Token::Open { .. } => scopes.push(Vec::new()),
            Token::Close { .. } => {
                if scopes.len() > 1 {
                    scopes.pop();
                }
            }
            Token::Key {
                name,
                offset,
                quoted,
                ..
            } => {
                let scope = scopes.last_mut().expect("at least the top scope");
                if let Some(&(_, _, first)) =
                    scope.iter().find(|(n, q, _)| *n == name && *q == quoted)
                {
                    return Some((name.to_string(), first, offset));
                }
                scope.push((name, quoted, offset));
            }
            Token::Str { .. } => {}
        }
    }
    None
}

/// Best-effort 1-based (line, column) of a dotted field path such as `actuator.j` or
/// `nodes.rig` in RON text: each component is searched as a `name:` key inside the scope of
/// the previous one. Index suffixes (`items[2]`) and components that are not keys (enum
/// variant names) are skipped. Falls back to the deepest component found, then to (1, 1).
pub fn locate(src: &str, field_path: &str) -> (usize, usize) {
    let tokens = scan(src);
    let keys: Vec<(&str, usize, usize)> = tokens
        .iter()
        .filter_map(|t| match t {
            Token::Key {
                name,
                offset,
                depth,
                quoted: false,
            } => Some((*name, *offset, *depth)),
            _ => None,
        })
        .collect();
    let closes: Vec<(usize, usize)> = tokens
        .iter()
        .filter_map(|t| match t {
            Token::Close { offset, depth } => Some((*offset, *depth)),
            _ => None,
        })
        .collect();
    let mut pos = 0usize; // search from this offset
    let mut scope_depth = 0usize; // keys must be deeper than this
    let mut scope_end = src.len();
    let mut found: Option<usize> = None;
    for comp in field_path.split('.') {
        let name = comp.split('[').next().unwrap_or(comp);
        if name.is_empty() {
            continue;
        }
        let hit = keys
            .iter()
            .find(|(n, o, d)| *o >= pos && *o < scope_end && *d > scope_depth && *n == name);
        if let Some(&(n, o, d)) = hit {
            found = Some(o);
            pos = o + n.len();
            scope_depth = d;
            scope_end = closes
                .iter()
                .find(|(co, cd)| *co > o && *cd < d)
                .map_or(src.len(), |(co, _)| *co);
        }
    }
    found.map_or((1, 1), |o| line_col(src, o))
}

/// Positions errors in one file: at a key (`rate_hz:`), or at a string literal after a key
/// (the second `"rig.u1"` of `connections`).
pub struct Locator<'a> {
    /// The file the errors are in.
    pub file: &'a Path,
    /// Its text.
    pub src: &'a str,
    tokens: Vec<Token<'a>>,
}

impl<'a> Locator<'a> {
    /// A locator over `src`, the text of `file`.
    pub fn new(file: &'a Path, src: &'a str) -> Locator<'a> {
        Locator {
            file,
            src,
            tokens: scan(src),
        }
    }

    /// Offset of the first key `name` (identifier or string) at or after `from`.
    pub fn key_after(&self, name: &str, from: usize) -> Option<usize> {
        self.tokens.iter().find_map(|t| match t {
            Token::Key {
                name: n, offset, ..
            } if *n == name && *offset >= from => Some(*offset),
            _ => None,
        })
    }

    /// Offset of the first key `name`.
    pub fn key(&self, name: &str) -> Option<usize> {
        self.key_after(name, 0)
    }

    /// Offset of the `n`-th (0-based) string `"lit"` (literal or key) in `from..to`.
    pub fn literal_in(&self, lit: &str, from: usize, to: usize, n: usize) -> Option<usize> {
        self.tokens
            .iter()
            .filter_map(|t| match t {
                Token::Str { text, offset } if *text == lit => Some(*offset),
                Token::Key {
                    name,
                    offset,
                    quoted: true,
                    ..
                } if *name == lit => Some(*offset),
                _ => None,
            })
            .filter(|o| (from..to).contains(o))
            .nth(n)
    }

    /// Offset of the first key `name` in `from..to`.
    pub fn key_in(&self, name: &str, from: usize, to: usize) -> Option<usize> {
        self.key_after(name, from).filter(|o| *o < to)
    }

    /// Offset of the `n`-th (0-based) string `"lit"` (literal or key) after the key
    /// `section`; the section's key when there is no such string.
    pub fn literal(&self, section: &str, lit: &str, n: usize) -> usize {
        let start = self.key(section).unwrap_or(0);
        self.literal_in(lit, start, self.src.len(), n)
            .unwrap_or(start)
    }

    /// An error at byte offset `offset`.
    pub fn at(&self, offset: usize, msg: impl Into<String>) -> ParamError {
        let (l, c) = line_col(self.src, offset);
        ParamError::new(self.file, l, c, msg)
    }

    /// An error at the key `key` (1:1 when it is not written).
    pub fn at_key(&self, key: &str, msg: impl Into<String>) -> ParamError {
        match self.key(key) {
            Some(o) => self.at(o, msg),
            None => ParamError::new(self.file, 1, 1, msg),
        }
    }

    /// An error at the `n`-th string `"lit"` after the key `section`.
    pub fn at_literal(
        &self,
        section: &str,
        lit: &str,
        n: usize,
        msg: impl Into<String>,
    ) -> ParamError {
        self.at(self.literal(section, lit, n), msg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_in_comments_and_strings_are_not_keys() {
        let src = "// rate_hz: 1\n(a: \"rate_hz: 2\", /* rate_hz: 3 */ rate_hz: 4)";
        let keys: Vec<_> = scan(src)
            .into_iter()
            .filter(|t| matches!(t, Token::Key { .. }))
            .collect();
        assert_eq!(keys.len(), 2);
        assert_eq!(locate(src, "rate_hz"), (2, 36));
    }

    #[test]
    fn duplicate_keys_are_found_per_scope() {
        assert_eq!(duplicate_key("(a: 1, b: (a: 2), c: [(a: 3)])"), None);
        let src = "(nodes: {\"rig\": X(), \"drive\": Y(), \"rig\": Z()})";
        let (name, first, second) = duplicate_key(src).unwrap();
        assert_eq!(name, "rig");
        assert_eq!((first, second), (9, 35));
        assert_eq!(
            duplicate_key("(a: 1, a: 2)").map(|d| d.2),
            Some(7),
            "struct fields too"
        );
    }

    #[test]
    fn locator_finds_the_nth_literal_after_a_section() {
        let src = "(x: \"a\", connections: [(from: \"a\", to: \"b\"), (from: \"a\")])";
        let loc = Locator::new(Path::new("g.ron"), src);
        assert_eq!(loc.literal("connections", "a", 0), 30);
        assert_eq!(loc.literal("connections", "a", 1), 52);
        assert_eq!(loc.literal("connections", "zz", 0), 9);
    }
}
