//! The runtime's modules form layers (docs/architecture.md, "Layers"): the `crate::`
//! references between the top-level modules of `runtime/src` make no circle, the graph data
//! reads without the plug-in API, the plug-in API (`kind`) without the node loop, and every
//! source file is a module (no orphan).
//!
//! Read from the source as it is: every `crate::X` (and `$crate::X`) in code — comments and
//! string literals left out — is an edge from the top-level module of its file to `X`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Edges between top-level modules: from → to → where (the first `file:line` that says so).
type Edges = BTreeMap<String, BTreeMap<String, String>>;

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn rs_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()))
        .map(|e| e.expect("directory entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The top-level module a file of `src` belongs to (`None`: the crate root).
fn top_module(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).expect("under src");
    let first = rel.components().next()?.as_os_str().to_str()?.to_string();
    let name = first.strip_suffix(".rs").unwrap_or(&first).to_string();
    (name != "lib").then_some(name)
}

/// `text` with comments and the contents of string and char literals blanked out (line
/// breaks kept, so that line numbers stay).
fn code_of(text: &str) -> String {
    let s: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    let blank = |c: char| if c == '\n' { '\n' } else { ' ' };
    let mut i = 0;
    while i < s.len() {
        let c = s[i];
        let next = s.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < s.len() && s[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < s.len() {
                if s[i] == '/' && s.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if s[i] == '*' && s.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    out.push(blank(s[i]));
                    i += 1;
                }
            }
        } else if c == 'r' && (i == 0 || !ident(s[i - 1])) && matches!(next, Some('"') | Some('#'))
        {
            // A raw string r"..." or r#"..."#.
            let mut j = i + 1;
            let mut hashes = 0;
            while s.get(j) == Some(&'#') {
                hashes += 1;
                j += 1;
            }
            if s.get(j) != Some(&'"') {
                out.push(c);
                i += 1;
                continue;
            }
            j += 1;
            while j < s.len() {
                if s[j] == '"' && (1..=hashes).all(|h| s.get(j + h) == Some(&'#')) {
                    j += 1 + hashes;
                    break;
                }
                out.push(blank(s[j]));
                j += 1;
            }
            i = j;
        } else if c == '"' {
            i += 1;
            while i < s.len() && s[i] != '"' {
                if s[i] == '\\' {
                    i += 1;
                }
                if i < s.len() {
                    out.push(blank(s[i]));
                }
                i += 1;
            }
            i += 1;
        } else if c == '\'' && next == Some('\\') {
            // '\n', '\'', '\u{..}': the quote, the backslash, the escaped character.
            i += 3;
            while i < s.len() && s[i] != '\'' {
                i += 1;
            }
            i += 1;
        } else if c == '\'' && s.get(i + 2) == Some(&'\'') {
            i += 3;
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

/// The modules named right after each `crate::` in `code` (`crate::{a, b::c}` names a and
/// b), with their line.
fn references(code: &str) -> Vec<(String, usize)> {
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    let mut out = Vec::new();
    for (n, line) in code.lines().enumerate() {
        let mut rest = line;
        while let Some(at) = rest.find("crate::") {
            let before = rest[..at].chars().next_back();
            let after = &rest[at + "crate::".len()..];
            rest = after;
            if before.is_some_and(ident) {
                continue; // e.g. `my_crate::`
            }
            if let Some(group) = after.strip_prefix('{') {
                let inner = group.split('}').next().unwrap_or("");
                for item in inner.split(',') {
                    let name: String = item.trim().chars().take_while(|&c| ident(c)).collect();
                    if !name.is_empty() {
                        out.push((name, n + 1));
                    }
                }
            } else {
                let name: String = after.chars().take_while(|&c| ident(c)).collect();
                if !name.is_empty() {
                    out.push((name, n + 1));
                }
            }
        }
    }
    out
}

/// Every `crate::` edge between the top-level modules of `src`.
fn edges(src: &Path) -> Edges {
    let mut files = Vec::new();
    rs_files(src, &mut files);
    let modules: BTreeSet<String> = files.iter().filter_map(|f| top_module(src, f)).collect();
    let mut edges = Edges::new();
    for f in &files {
        let Some(from) = top_module(src, f) else {
            continue;
        };
        let text = std::fs::read_to_string(f).expect("readable source");
        let rel = f
            .strip_prefix(src.parent().expect("crate dir"))
            .unwrap_or(f);
        let out = edges.entry(from.clone()).or_default();
        for (to, line) in references(&code_of(&text)) {
            if to != from && modules.contains(&to) {
                out.entry(to)
                    .or_insert_with(|| format!("{}:{line}", rel.display()));
            }
        }
    }
    edges
}

/// A circle of `edges`, as the modules along it (the first one repeated at the end).
fn find_cycle(edges: &Edges) -> Option<Vec<String>> {
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        Open,
        Done,
    }
    fn visit(
        v: &str,
        edges: &Edges,
        marks: &mut BTreeMap<String, Mark>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        marks.insert(v.to_string(), Mark::Open);
        path.push(v.to_string());
        for w in edges.get(v).into_iter().flat_map(|m| m.keys()) {
            match marks.get(w.as_str()).copied().unwrap_or(Mark::New) {
                Mark::Open => {
                    let start = path.iter().position(|p| p == w).expect("on the path");
                    let mut cycle = path[start..].to_vec();
                    cycle.push(w.clone());
                    return Some(cycle);
                }
                Mark::New => {
                    if let Some(c) = visit(w, edges, marks, path) {
                        return Some(c);
                    }
                }
                Mark::Done => {}
            }
        }
        path.pop();
        marks.insert(v.to_string(), Mark::Done);
        None
    }
    let mut marks = BTreeMap::new();
    for v in edges.keys() {
        if marks.get(v.as_str()).copied().unwrap_or(Mark::New) == Mark::New
            && let Some(c) = visit(v, edges, &mut marks, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

/// The modules `from` reaches over `edges` (itself left out).
fn reach(edges: &Edges, from: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![from.to_string()];
    while let Some(v) = todo.pop() {
        for w in edges.get(&v).into_iter().flat_map(|m| m.keys()) {
            if w != from && seen.insert(w.clone()) {
                todo.push(w.clone());
            }
        }
    }
    seen
}

/// The circle in words: each edge with the line that makes it.
fn describe(edges: &Edges, cycle: &[String]) -> String {
    cycle
        .windows(2)
        .map(|w| format!("  {} -> {}  ({})", w[0], w[1], edges[&w[0]][&w[1]]))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn the_runtime_modules_make_no_circle() {
    let edges = edges(&src());
    assert!(edges.len() > 10, "too few modules read: {edges:?}");
    if let Some(cycle) = find_cycle(&edges) {
        panic!(
            "the runtime's modules make a circle:\n{}\n(docs/architecture.md, \"Layers\": a module imports only the layers below its own)",
            describe(&edges, &cycle)
        );
    }
}

#[test]
fn graph_reads_without_the_plug_in_api_and_kind_without_the_loop() {
    let edges = edges(&src());
    for (module, never) in [
        (
            "graph",
            &[
                "kind",
                "node",
                "node_loop",
                "exec",
                "recorder",
                "supervisor",
            ][..],
        ),
        (
            "kind",
            &[
                "node_loop",
                "exec",
                "recorder",
                "supervisor",
                "cycles",
                "lifecycle",
            ][..],
        ),
    ] {
        let reached = reach(&edges, module);
        let bad: Vec<_> = never.iter().filter(|m| reached.contains(**m)).collect();
        assert!(
            bad.is_empty(),
            "`{module}` reaches {bad:?}; it imports {:?}",
            edges.get(module)
        );
    }
}

#[test]
fn every_source_file_is_a_module() {
    let src = src();
    let mut files = Vec::new();
    rs_files(&src, &mut files);
    for f in files {
        let name = f.file_stem().and_then(|s| s.to_str()).expect("file name");
        if name == "lib" || name == "main" {
            continue;
        }
        // `a/b.rs` is declared in `a/mod.rs` (or `a.rs`), `a/mod.rs` and `a.rs` in the
        // parent folder's `mod.rs` or, at the top, in `lib.rs`.
        let (name, dir) = if name == "mod" {
            let dir = f.parent().expect("a folder");
            let n = dir
                .file_name()
                .and_then(|s| s.to_str())
                .expect("folder name");
            (n.to_string(), dir.parent().expect("a parent"))
        } else {
            (name.to_string(), f.parent().expect("a folder"))
        };
        let parent = if dir == src {
            src.join("lib.rs")
        } else if dir.join("mod.rs").is_file() {
            dir.join("mod.rs")
        } else {
            dir.with_extension("rs")
        };
        let code = code_of(&std::fs::read_to_string(&parent).unwrap_or_default());
        let declared = code.lines().any(|l| {
            let l = l.trim_start();
            let l = l
                .strip_prefix("pub(crate) ")
                .or(l.strip_prefix("pub "))
                .unwrap_or(l);
            l.strip_prefix("mod ")
                .is_some_and(|r| r.trim_end().trim_end_matches(';').trim() == name)
        });
        assert!(
            declared,
            "{} is not a module of {} (an orphan: declare it or delete it)",
            f.display(),
            parent.display()
        );
    }
}

#[test]
fn the_checks_see_what_they_look_for() {
    // The reader: comments and strings are not code; `crate::{a, b}` names both.
    let code = code_of(
        "use crate::a; // crate::b\n/* crate::c */ let s = \"crate::d\";\nuse crate::{e, f::g};\nlet c = '\"'; $crate::i\nlet q = '\\''; let r = r#\"crate::k\"#; crate::j",
    );
    let names: Vec<String> = references(&code).into_iter().map(|(n, _)| n).collect();
    assert_eq!(names, ["a", "e", "f", "i", "j"]);
    // The circle finder finds a circle of three and none in a chain.
    let mut edges = Edges::new();
    for (a, b) in [("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")] {
        edges
            .entry(a.into())
            .or_default()
            .insert(b.into(), "here".into());
    }
    let cycle = find_cycle(&edges).expect("a circle");
    assert_eq!(cycle.first(), cycle.last());
    assert_eq!(cycle.len(), 4, "{cycle:?}");
    edges.get_mut("c").expect("c").remove("a");
    assert_eq!(find_cycle(&edges), None);
    assert_eq!(reach(&edges, "a"), ["b", "c", "d"].map(String::from).into());
}
