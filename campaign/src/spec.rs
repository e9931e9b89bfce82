//! The campaign file (`campaigns/*.ron`): read like a graph file, every error one sentence
//! at `file:line:column`, and checked against the graph before anything runs.
//!
//! ```ron
//! Campaign(
//!     graph: "../graphs/quickstart.ron",
//!     node: "emulator",
//!     candidates: { "fan": "../loads/fan.ron" },
//!     sweeps: [(name: "disc", base: "../loads/parker_rotor.ron", param: "j", values: [1e-6, 2e-6])],
//!     segment: 2.0,
//!     settle: 1.0,
//!     criteria: { "i1_rms": Rms("rig.sensors.i1") },
//!     constraints: [(criterion: "i1_rms", max: 1.5)],
//!     rank_by: "i1_rms",
//! )
//! ```
//!
//! Paths are relative to the campaign file. The candidates are the `candidates` map in
//! the order of their names, then every sweep's values in the order written.

use crate::criteria::Criterion;
use hil_config::{Locator, ParamError};
use hil_models::load::{LoadSpec, load_spec_file};
use hil_runtime::graph::{Graph, Overrides};
use hil_runtime::kind::Registry;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A sweep: one candidate per value of one parameter of a base load.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// Prefix of the candidates' names (`disc` gives `disc j=2e-6`).
    pub name: String,
    /// The load file the values change.
    pub base: String,
    /// The parameter (a field of the load, as `hil set` names it, e.g. `j`).
    pub param: String,
    /// Its values, SI.
    pub values: Vec<f64>,
}

/// A bound on a criterion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Constraint {
    /// The criterion's name.
    pub criterion: String,
    /// Smallest value allowed.
    #[serde(default)]
    pub min: Option<f64>,
    /// Largest value allowed.
    #[serde(default)]
    pub max: Option<f64>,
}

impl Constraint {
    /// Whether `v` meets the bound (`NaN` never does).
    pub fn holds(&self, v: f64) -> bool {
        !v.is_nan() && self.min.is_none_or(|m| v >= m) && self.max.is_none_or(|m| v <= m)
    }

    /// The bound as text, e.g. `i1_peak ≤ 1.5`.
    pub fn describe(&self) -> String {
        match (self.min, self.max) {
            (Some(a), Some(b)) => format!("{a} ≤ {} ≤ {b}", self.criterion),
            (Some(a), None) => format!("{} ≥ {a}", self.criterion),
            (None, Some(b)) => format!("{} ≤ {b}", self.criterion),
            (None, None) => format!("{} (no bound)", self.criterion),
        }
    }
}

/// `Ascending("x")`/`Descending("x")` as written in the file.
#[derive(Debug, Clone, Deserialize)]
enum Direction {
    Ascending(String),
    Descending(String),
}

/// `rank_by` as written: a bare name (ascending) or a direction.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum RankByFile {
    Name(String),
    Directed(Direction),
}

/// How candidates are ranked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RankBy {
    /// The criterion.
    pub criterion: String,
    /// Largest first (else smallest first).
    pub descending: bool,
}

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, rename = "Campaign")]
struct CampaignFile {
    graph: String,
    node: String,
    #[serde(default)]
    candidates: BTreeMap<String, String>,
    #[serde(default)]
    sweeps: Vec<Sweep>,
    segment: f64,
    #[serde(default)]
    settle: f64,
    criteria: BTreeMap<String, Criterion>,
    #[serde(default)]
    constraints: Vec<Constraint>,
    rank_by: RankByFile,
}

/// Where a candidate's load comes from.
#[derive(Debug, Clone)]
pub enum Load {
    /// A load file, absolute.
    File(PathBuf),
    /// A sweep's value of `param` on `base`: the load (or why it is not valid: the
    /// candidate is refused).
    Swept {
        /// The base file, absolute.
        base: PathBuf,
        /// The load with the value set, or why the value is not valid.
        spec: Result<LoadSpec, String>,
    },
}

/// One candidate.
#[derive(Debug, Clone)]
pub struct Candidate {
    /// Its name (`fan`, `disc j=2e-6`).
    pub name: String,
    /// Its index among the campaign's candidates (shards take every N-th).
    pub index: usize,
    /// Its load.
    pub load: Load,
}

impl Candidate {
    /// A file name for its trace and generated load (no `/`, no blanks).
    pub fn file_stem(&self) -> String {
        file_stem(&self.name)
    }
}

/// `name` as a file name: letters, digits, `-_.=+` kept, anything else `_`.
pub fn file_stem(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.=+".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// A checked campaign.
#[derive(Debug, Clone)]
pub struct Campaign {
    /// The campaign file, absolute.
    pub file: PathBuf,
    /// Its name: the file's stem (`quickstart`).
    pub name: String,
    /// The graph file, absolute.
    pub graph_file: PathBuf,
    /// The graph as checked (its own mode and length).
    pub graph: Graph,
    /// The node each candidate replaces.
    pub node: String,
    /// The candidates, in order.
    pub candidates: Vec<Candidate>,
    /// Scored time per candidate, s.
    pub segment: f64,
    /// Unscored time after each swap (realtime), s.
    pub settle: f64,
    /// The criteria, by name.
    pub criteria: BTreeMap<String, Criterion>,
    /// The constraints.
    pub constraints: Vec<Constraint>,
    /// The ranking.
    pub rank_by: RankBy,
    /// The columns the graph's recorder writes.
    pub columns: Vec<String>,
}

impl Campaign {
    /// Reads and checks a campaign file with the kinds of `registry`: every error is
    /// one sentence at `file:line:column` (bad input, exit 2).
    pub fn load(path: &Path, registry: &Registry) -> Result<Campaign, ParamError> {
        let file = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
        let src = hil_config::read_source(&file)?;
        let f: CampaignFile = hil_config::parse_ron(&src, &file)?;
        let loc = Locator::new(&file, &src);
        let dir = file.parent().unwrap_or(Path::new(".")).to_path_buf();
        let name = file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "campaign".into());
        let graph_file = hil_config::resolve(&dir, Path::new(&f.graph));
        if !graph_file.is_file() {
            return Err(loc.at_literal(
                "graph",
                &f.graph,
                0,
                format!(
                    "graph file {} does not exist; give a graph file relative to the campaign file",
                    graph_file.display()
                ),
            ));
        }
        let graph = Graph::load_with(&graph_file, &Overrides::default(), registry)?;
        let Some(info) = graph.node(&f.node) else {
            let names: Vec<_> = graph
                .nodes
                .iter()
                .map(|n| format!("`{}`", n.name))
                .collect();
            return Err(loc.at_literal(
                "node",
                &f.node,
                0,
                format!(
                    "the graph has no node `{}`; its nodes are {}",
                    f.node,
                    names.join(", ")
                ),
            ));
        };
        if info.kind != "LoadModel" {
            return Err(loc.at_literal(
                "node",
                &f.node,
                0,
                format!(
                    "node `{}` is a {}, not a LoadModel: a campaign replaces the load of a LoadModel node",
                    f.node, info.kind
                ),
            ));
        }
        if !(f.segment.is_finite() && f.segment > 0.0) {
            return Err(loc.at_key(
                "segment",
                format!("segment must be a positive time in s, got {}", f.segment),
            ));
        }
        if !(f.settle.is_finite() && f.settle >= 0.0) {
            return Err(loc.at_key(
                "settle",
                format!("settle must be a time ≥ 0 s, got {}", f.settle),
            ));
        }
        let columns: Vec<String> = graph
            .nodes
            .iter()
            .find(|n| n.is_recorder())
            .map(|r| hil_runtime::trace::TraceLayout::new(&graph, r).header)
            .unwrap_or_default();
        if columns.is_empty() {
            return Err(loc.at_literal(
                "graph",
                &f.graph,
                0,
                "the graph records nothing: add a Recorder node and `record:` so that candidates can be scored",
            ));
        }
        for (cname, c) in &f.criteria {
            for s in c.signals() {
                if !columns.iter().any(|col| col == s) {
                    let at = loc
                        .literal_in(s, loc.key(cname).unwrap_or(0), src.len(), 0)
                        .or_else(|| loc.key(cname))
                        .unwrap_or(0);
                    return Err(loc.at(
                        at,
                        format!(
                            "criterion `{cname}` reads `{s}`, which the graph does not record; recorded columns are {}",
                            shown(&columns)
                        ),
                    ));
                }
            }
            if let Criterion::SettlingTime { band, target, .. } = c
                && !(band.is_finite() && *band > 0.0 && target.is_finite())
            {
                return Err(loc.at_key(
                    cname,
                    format!(
                        "criterion `{cname}`: band must be a positive number in the signal's unit and target finite"
                    ),
                ));
            }
        }
        let names: Vec<String> = f.criteria.keys().map(|k| format!("`{k}`")).collect();
        let known = |c: &str| f.criteria.contains_key(c);
        for (n, c) in f.constraints.iter().enumerate() {
            if !known(&c.criterion) {
                return Err(loc.at_literal(
                    "constraints",
                    &c.criterion,
                    0,
                    format!(
                        "constraint {} names no criterion `{}`; the criteria are {}",
                        n + 1,
                        c.criterion,
                        names.join(", ")
                    ),
                ));
            }
            if c.min.is_none() && c.max.is_none() {
                return Err(loc.at_literal(
                    "constraints",
                    &c.criterion,
                    0,
                    format!(
                        "constraint on `{}` has no bound; give `min:` and/or `max:`",
                        c.criterion
                    ),
                ));
            }
        }
        let rank_by = match f.rank_by {
            RankByFile::Name(c) | RankByFile::Directed(Direction::Ascending(c)) => RankBy {
                criterion: c,
                descending: false,
            },
            RankByFile::Directed(Direction::Descending(c)) => RankBy {
                criterion: c,
                descending: true,
            },
        };
        if !known(&rank_by.criterion) {
            return Err(loc.at_literal(
                "rank_by",
                &rank_by.criterion,
                0,
                format!(
                    "rank_by names no criterion `{}`; the criteria are {}",
                    rank_by.criterion,
                    names.join(", ")
                ),
            ));
        }
        let mut candidates = Vec::new();
        for (cname, p) in &f.candidates {
            let abs = hil_config::resolve(&dir, Path::new(p));
            if !abs.is_file() {
                return Err(loc.at_literal(
                    "candidates",
                    p,
                    0,
                    format!(
                        "candidate `{cname}`: load file {} does not exist; give a load file relative to the campaign file",
                        abs.display()
                    ),
                ));
            }
            candidates.push(Candidate {
                name: cname.clone(),
                index: candidates.len(),
                load: Load::File(abs),
            });
        }
        let mut from = loc.key("sweeps").unwrap_or(0);
        for s in &f.sweeps {
            let at_param = loc.key_after("param", from).unwrap_or(from);
            let base = hil_config::resolve(&dir, Path::new(&s.base));
            if !base.is_file() {
                return Err(loc.at_literal(
                    "sweeps",
                    &s.base,
                    0,
                    format!(
                        "sweep `{}`: base load file {} does not exist; give a load file relative to the campaign file",
                        s.name,
                        base.display()
                    ),
                ));
            }
            let spec = load_spec_file(&base)?;
            let fields: Vec<String> = spec.fields().into_iter().map(|(n, _)| n).collect();
            if !fields.contains(&s.param) {
                return Err(loc.at(
                    at_param,
                    format!(
                        "sweep `{}`: the load {} has no parameter `{}`; its parameters are {}",
                        s.name,
                        s.base,
                        s.param,
                        shown(&fields)
                    ),
                ));
            }
            for &v in &s.values {
                candidates.push(Candidate {
                    name: format!("{} {}={v:e}", s.name, s.param),
                    index: candidates.len(),
                    load: Load::Swept {
                        base: base.clone(),
                        spec: spec.with_field(&s.param, v),
                    },
                });
            }
            from = at_param + 1;
        }
        if candidates.is_empty() {
            let at = loc.key("candidates").or(loc.key("sweeps")).unwrap_or(0);
            return Err(loc.at(
                at,
                "the campaign has no candidate: give at least one load in `candidates` or one value in a sweep",
            ));
        }
        let mut seen = std::collections::BTreeSet::new();
        for c in &candidates {
            if !seen.insert(c.file_stem()) {
                return Err(loc.at_key(
                    "candidates",
                    format!(
                        "two candidates are named `{}` (as a file name); rename one",
                        c.name
                    ),
                ));
            }
        }
        Ok(Campaign {
            file,
            name,
            graph_file,
            graph,
            node: f.node,
            candidates,
            segment: f.segment,
            settle: f.settle,
            criteria: f.criteria,
            constraints: f.constraints,
            rank_by,
            columns,
        })
    }

    /// The signals the overlay plots show: those the criteria read, in order of first use.
    pub fn key_signals(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for c in self.criteria.values() {
            for s in c.signals() {
                if !out.iter().any(|o| o == s) {
                    out.push(s.to_string());
                }
            }
        }
        out
    }
}

fn shown(items: &[String]) -> String {
    let v: Vec<String> = items
        .iter()
        .filter(|c| !c.starts_with("gen.") && *c != "cycle")
        .map(|c| format!("`{c}`"))
        .collect();
    v.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    struct R {
        r: RankByFile,
    }

    #[test]
    fn rank_by_is_a_name_or_a_direction() {
        let a: R = hil_config::ron_options().from_str("(r: \"x\")").unwrap();
        assert!(matches!(a.r, RankByFile::Name(n) if n == "x"));
        let d: R = hil_config::ron_options()
            .from_str("(r: Descending(\"y\"))")
            .unwrap();
        assert!(matches!(d.r, RankByFile::Directed(Direction::Descending(n)) if n == "y"));
    }

    #[test]
    fn file_stems_keep_no_blanks_or_slashes() {
        assert_eq!(file_stem("disc j=2e-6"), "disc_j=2e-6");
        assert_eq!(file_stem("a/b"), "a_b");
    }
}
