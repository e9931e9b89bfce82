//! Positions in RON text: byte offset → line and column, and a dotted field path
//! (`actuator.j`) → the position of its key.

/// Line and column (1-based) of byte offset `offset` in `src`.
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let before = &src[..offset.min(src.len())];
    let line = 1 + before.matches('\n').count();
    let col = 1 + before.rsplit('\n').next().map_or(0, |l| l.chars().count());
    (line, col)
}

/// A key (`name:`) found in RON text, with its byte offset and paren/bracket depth.
struct Key<'a> {
    name: &'a str,
    offset: usize,
    depth: usize,
}

/// Scans RON text for `identifier :` keys and for scope closings, skipping strings and
/// comments. Returns the keys and, for each key, the offset where its enclosing scope ends.
fn scan_keys(src: &str) -> (Vec<Key<'_>>, Vec<(usize, usize)>) {
    let b = src.as_bytes();
    let mut keys = Vec::new();
    let mut closes = Vec::new(); // (offset, depth after close)
    let mut depth = 0usize;
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        match c {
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
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    if b[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
                i += 1;
            }
            b'(' | b'[' | b'{' => {
                depth += 1;
                i += 1;
            }
            b')' | b']' | b'}' => {
                depth = depth.saturating_sub(1);
                closes.push((i, depth));
                i += 1;
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let start = i;
                while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                    i += 1;
                }
                let mut j = i;
                while j < b.len()
                    && (b[j] == b' ' || b[j] == b'\t' || b[j] == b'\r' || b[j] == b'\n')
                {
                    j += 1;
                }
                if j < b.len() && b[j] == b':' && !(j + 1 < b.len() && b[j + 1] == b':') {
                    keys.push(Key {
                        name: &src[start..i],
                        offset: start,
                        depth,
                    });
                }
            }
            _ => i += 1,
        }
    }
    (keys, closes)
}

/// Best-effort 1-based (line, column) of a dotted field path such as `actuator.j` or
/// `nodes.rig` in RON text: each component is searched as a `name:` key inside the scope of
/// the previous one. Index suffixes (`items[2]`) and components that are not keys (enum
/// variant names) are skipped. Falls back to the deepest component found, then to (1, 1).
pub fn locate(src: &str, field_path: &str) -> (usize, usize) {
    let (keys, closes) = scan_keys(src);
    let mut pos = 0usize; // search from this offset
    let mut scope_depth = 0usize; // keys must be deeper than this
    let mut scope_end = src.len();
    let mut found: Option<usize> = None;
    for comp in field_path.split('.') {
        let name = comp.split('[').next().unwrap_or(comp);
        if name.is_empty() {
            continue;
        }
        let hit = keys.iter().find(|k| {
            k.offset >= pos && k.offset < scope_end && k.depth > scope_depth && k.name == name
        });
        if let Some(k) = hit {
            found = Some(k.offset);
            pos = k.offset + k.name.len();
            scope_depth = k.depth;
            scope_end = closes
                .iter()
                .find(|(o, d)| *o > k.offset && *d < k.depth)
                .map_or(src.len(), |(o, _)| *o);
        }
    }
    found.map_or((1, 1), |o| line_col(src, o))
}
