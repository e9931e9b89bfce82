//! The campaign's results: one [`Row`] per candidate in a [`Summary`], ranked, and written
//! as `summary.json`, `summary.csv`, `report.html` (one self-contained page) and
//! `overlays.png` into the campaign's folder.

use crate::criteria::Criterion;
use crate::spec::{Campaign, Constraint, RankBy};
use hil_tools::plot::{Panel, Series, decimate, draw_panels};
use hil_tools::trace::Trace;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// How a candidate's run went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Ran and was scored.
    Ok,
    /// Its spec was not accepted (invalid load, refused swap): it did not run.
    Refused,
    /// It ran but failed (a runtime error, a limit trip, an interruption).
    Failed,
}

/// A constraint and whether a candidate meets it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// The constraint as text (`i1_peak ≤ 1.5`).
    pub constraint: String,
    /// Whether it holds.
    pub pass: bool,
}

/// One candidate's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Index among the campaign's candidates.
    pub index: usize,
    /// Name.
    pub name: String,
    /// The load file it ran with.
    pub spec: String,
    /// How its run went.
    pub status: Status,
    /// Why it was refused or failed.
    #[serde(default)]
    pub reason: Option<String>,
    /// Every criterion's value (`null`: not defined, e.g. never settled, or not run).
    pub criteria: BTreeMap<String, Option<f64>>,
    /// Every constraint, met or not.
    pub constraints: Vec<Check>,
    /// Whether it meets every constraint.
    pub pass: bool,
    /// 1 = best; `null` for a candidate that was not scored.
    pub rank: Option<usize>,
    /// Its trace (relative to the summary's folder, or absolute).
    #[serde(default)]
    pub trace: Option<String>,
    /// The scored cycles `[start, end)` of its trace.
    #[serde(default)]
    pub window: Option<[u64; 2]>,
    /// Cycles of the window that were not clean: missed a deadline, ran the fallback, or
    /// have no row (always 0 in lockstep; realtime criteria with disturbed cycles differ
    /// from lockstep's by what the disturbance did).
    #[serde(default)]
    pub disturbed: u64,
}

impl Row {
    /// A candidate that did not run (refused or failed before a trace).
    pub fn without_run(index: usize, name: &str, spec: &str, status: Status, why: String) -> Row {
        Row {
            index,
            name: name.into(),
            spec: spec.into(),
            status,
            reason: Some(why),
            criteria: BTreeMap::new(),
            constraints: Vec::new(),
            pass: false,
            rank: None,
            trace: None,
            window: None,
            disturbed: 0,
        }
    }
}

/// A campaign's (or a shard's) results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The campaign's name.
    pub campaign: String,
    /// The campaign file.
    pub file: String,
    /// The graph file.
    pub graph: String,
    /// The node the candidates replace.
    pub node: String,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// `I/N` for a shard's partial summary (0-based I), `null` for a whole one.
    pub shard: Option<String>,
    /// Candidates of the whole campaign.
    pub candidates: usize,
    /// Cycle rate, Hz.
    pub rate_hz: f64,
    /// Scored time per candidate, s.
    pub segment: f64,
    /// Unscored time after a swap, s.
    pub settle: f64,
    /// The criteria.
    pub criteria: BTreeMap<String, Criterion>,
    /// The constraints.
    pub constraints: Vec<Constraint>,
    /// The ranking.
    pub rank_by: RankBy,
    /// The signals the overlays show.
    pub key_signals: Vec<String>,
    /// One row per candidate run here, in candidate order.
    pub rows: Vec<Row>,
}

impl Summary {
    /// An empty summary of campaign `c` run in `mode`.
    pub fn of(c: &Campaign, mode: &str, shard: Option<String>) -> Summary {
        Summary {
            campaign: c.name.clone(),
            file: c.file.display().to_string(),
            graph: c.graph_file.display().to_string(),
            node: c.node.clone(),
            mode: mode.into(),
            shard,
            candidates: c.candidates.len(),
            rate_hz: c.graph.spec.rate_hz,
            segment: c.segment,
            settle: c.settle,
            criteria: c.criteria.clone(),
            constraints: c.constraints.clone(),
            rank_by: c.rank_by.clone(),
            key_signals: c.key_signals(),
            rows: Vec::new(),
        }
    }

    /// Ranks the scored rows: those that meet every constraint first, then by the
    /// `rank_by` criterion (smallest first unless descending), ties by candidate order.
    /// Rows not scored (or whose criterion is undefined) get no rank.
    pub fn rank(&mut self) {
        let key = self.rank_by.criterion.clone();
        let value = |r: &Row| r.criteria.get(&key).copied().flatten();
        let mut order: Vec<usize> = (0..self.rows.len())
            .filter(|&i| self.rows[i].status == Status::Ok && value(&self.rows[i]).is_some())
            .collect();
        let desc = self.rank_by.descending;
        order.sort_by(|&a, &b| {
            let (ra, rb) = (&self.rows[a], &self.rows[b]);
            let (va, vb) = (value(ra).unwrap(), value(rb).unwrap());
            rb.pass
                .cmp(&ra.pass)
                .then(if desc {
                    vb.total_cmp(&va)
                } else {
                    va.total_cmp(&vb)
                })
                .then(ra.index.cmp(&rb.index))
        });
        for r in self.rows.iter_mut() {
            r.rank = None;
        }
        for (k, &i) in order.iter().enumerate() {
            self.rows[i].rank = Some(k + 1);
        }
        self.rows.sort_by_key(|r| r.index);
    }

    /// The rows best first (unranked ones last, in candidate order).
    pub fn ranked(&self) -> Vec<&Row> {
        let mut v: Vec<&Row> = self.rows.iter().collect();
        v.sort_by_key(|r| (r.rank.unwrap_or(usize::MAX), r.index));
        v
    }

    /// Whether every candidate failed or was refused (exit 1).
    pub fn all_failed(&self) -> bool {
        self.rows.iter().all(|r| r.status != Status::Ok)
    }

    /// The ranking as a table for the terminal.
    pub fn table(&self) -> String {
        let crit: Vec<&String> = self.criteria.keys().collect();
        let mut head = vec!["rank".to_string(), "candidate".into(), "status".into()];
        head.extend(crit.iter().map(|c| c.to_string()));
        head.push("constraints".into());
        let mut rows: Vec<Vec<String>> = vec![head];
        for r in self.ranked() {
            let mut line = vec![
                r.rank.map_or("-".into(), |k| k.to_string()),
                r.name.clone(),
                status_text(r.status).into(),
            ];
            for c in &crit {
                line.push(num(r.criteria.get(*c).copied().flatten()));
            }
            line.push(if r.status != Status::Ok {
                r.reason.clone().unwrap_or_default()
            } else if r.constraints.is_empty() {
                "-".into()
            } else {
                r.constraints
                    .iter()
                    .map(|c| format!("{} {}", if c.pass { "pass" } else { "FAIL" }, c.constraint))
                    .collect::<Vec<_>>()
                    .join(", ")
            });
            rows.push(line);
        }
        let cols = rows[0].len();
        let widths: Vec<usize> = (0..cols - 1)
            .map(|j| rows.iter().map(|r| r[j].chars().count()).max().unwrap_or(0))
            .collect();
        let mut out = String::new();
        for r in &rows {
            for (j, cell) in r.iter().enumerate() {
                if j + 1 < cols {
                    let _ = write!(out, "{cell:<w$}  ", w = widths[j]);
                } else {
                    out.push_str(cell);
                }
            }
            out.push('\n');
        }
        out
    }

    /// Writes `summary.json`, `summary.csv`, `report.html` and `overlays.png` into `dir`
    /// (traces are read from `dir` when their path is relative).
    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir)?;
        std::fs::write(
            dir.join("summary.json"),
            serde_json::to_string_pretty(self)? + "\n",
        )?;
        std::fs::write(dir.join("summary.csv"), self.csv())?;
        let panels = self.overlay_panels(dir);
        let title = format!("campaign {}: the candidates' key signals", self.campaign);
        let mut svg = String::new();
        if !panels.is_empty() {
            draw_panels(&dir.join("overlays.png"), &title, &panels, 1)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let tmp = dir.join(".overlays.svg");
            draw_panels(&tmp, &title, &panels, 1).map_err(|e| anyhow::anyhow!("{e}"))?;
            svg = std::fs::read_to_string(&tmp)?;
            let _ = std::fs::remove_file(&tmp);
            if let Some(i) = svg.find("<svg") {
                svg = svg[i..].to_string();
            }
        }
        std::fs::write(dir.join("report.html"), self.html(&svg))?;
        Ok(())
    }

    /// The CSV: a row per candidate, best first.
    pub fn csv(&self) -> String {
        let crit: Vec<&String> = self.criteria.keys().collect();
        let mut out = String::from("rank,candidate,spec,status,reason");
        for c in &crit {
            out.push(',');
            out.push_str(&csv_cell(c));
        }
        for c in &self.constraints {
            out.push(',');
            out.push_str(&csv_cell(&c.describe()));
        }
        out.push_str(",pass\n");
        for r in self.ranked() {
            let _ = write!(
                out,
                "{},{},{},{},{}",
                r.rank.map_or(String::new(), |k| k.to_string()),
                csv_cell(&r.name),
                csv_cell(&r.spec),
                status_text(r.status),
                csv_cell(r.reason.as_deref().unwrap_or(""))
            );
            for c in &crit {
                out.push(',');
                if let Some(v) = r.criteria.get(*c).copied().flatten() {
                    let _ = write!(out, "{v}");
                }
            }
            for (k, _) in self.constraints.iter().enumerate() {
                out.push(',');
                if let Some(c) = r.constraints.get(k) {
                    out.push_str(if c.pass { "pass" } else { "fail" });
                }
            }
            let _ = writeln!(out, ",{}", r.status == Status::Ok && r.pass);
        }
        out
    }

    fn trace_path(&self, dir: &Path, r: &Row) -> Option<PathBuf> {
        let t = r.trace.as_ref()?;
        let p = Path::new(t);
        Some(if p.is_absolute() {
            p.to_path_buf()
        } else {
            dir.join(p)
        })
    }

    /// One panel per key signal, a line per scored candidate over its window (s from the
    /// window's start).
    fn overlay_panels(&self, dir: &Path) -> Vec<Panel> {
        let mut panels: Vec<Panel> = self
            .key_signals
            .iter()
            .map(|s| Panel {
                title: s.clone(),
                x_label: "t in the scored window (s)".into(),
                y_label: s.clone(),
                ..Panel::default()
            })
            .collect();
        for r in self.ranked() {
            if r.status != Status::Ok {
                continue;
            }
            let Some(path) = self.trace_path(dir, r) else {
                continue;
            };
            let Ok(tr) = Trace::read(&path) else { continue };
            let (Some(cycle), Some(t)) = (tr.cycle(), tr.col("t")) else {
                continue;
            };
            let [a, b] = r.window.unwrap_or([0, u64::MAX]);
            let lo = cycle.partition_point(|&c| (c as u64) < a);
            let hi = cycle.partition_point(|&c| (c as u64) < b);
            if lo >= hi {
                continue;
            }
            let t0 = t[lo];
            let x: Vec<f64> = t[lo..hi].iter().map(|v| v - t0).collect();
            for (p, s) in panels.iter_mut().zip(&self.key_signals) {
                if let Some(y) = tr.col(s) {
                    let pts = decimate(&x, &y[lo..hi], 2000);
                    let (xs, ys): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
                    p.series.push(Series::line(r.name.clone(), &xs, &ys));
                }
            }
        }
        panels.retain(|p| !p.series.is_empty());
        panels
    }

    /// The self-contained HTML page.
    fn html(&self, overlay_svg: &str) -> String {
        let crit: Vec<&String> = self.criteria.keys().collect();
        let mut h = String::new();
        let _ = write!(
            h,
            "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>campaign {name}</title>\n<style>\
             body{{font-family:sans-serif;margin:2em;}} table{{border-collapse:collapse;}} \
             td,th{{border:1px solid #999;padding:3px 8px;text-align:right;}} td.l,th.l{{text-align:left;}} \
             .pass{{background:#c8f0c8;}} .fail{{background:#f6c0c0;}} .refused,.failed{{background:#eee;color:#a00;}}\
             </style></head><body>\n<h1>Campaign {name}</h1>\n<p>{mode} run of <code>{graph}</code>, node <code>{node}</code>: \
             {n} of {total} candidates, {seg} s scored each{settle}. Ranked by <code>{rank}</code> ({dir}); \
             candidates that fail a constraint rank after those that meet every one.</p>\n",
            name = esc(&self.campaign),
            mode = esc(&self.mode),
            graph = esc(&self.graph),
            node = esc(&self.node),
            n = self.rows.len(),
            total = self.candidates,
            seg = self.segment,
            settle = if self.mode == "realtime" {
                format!(" after {} s of settling", self.settle)
            } else {
                String::new()
            },
            rank = esc(&self.rank_by.criterion),
            dir = if self.rank_by.descending {
                "largest first"
            } else {
                "smallest first"
            },
        );
        h.push_str("<h2>Ranking</h2>\n<table><tr><th>rank</th><th class=\"l\">candidate</th><th class=\"l\">status</th>");
        for c in &crit {
            let _ = write!(h, "<th>{}</th>", esc(c));
        }
        for c in &self.constraints {
            let _ = write!(h, "<th>{}</th>", esc(&c.describe()));
        }
        h.push_str("<th class=\"l\">spec</th></tr>\n");
        for r in self.ranked() {
            let cls = match r.status {
                Status::Ok if r.pass => "pass",
                Status::Ok => "fail",
                Status::Refused => "refused",
                Status::Failed => "failed",
            };
            let _ = write!(
                h,
                "<tr class=\"{cls}\"><td>{}</td><td class=\"l\">{}</td><td class=\"l\">{}{}</td>",
                r.rank.map_or("–".into(), |k| k.to_string()),
                esc(&r.name),
                status_text(r.status),
                r.reason
                    .as_ref()
                    .map(|w| format!(": {}", esc(w)))
                    .unwrap_or_default()
            );
            for c in &crit {
                let _ = write!(h, "<td>{}</td>", num(r.criteria.get(*c).copied().flatten()));
            }
            for (k, _) in self.constraints.iter().enumerate() {
                match r.constraints.get(k) {
                    Some(c) if c.pass => h.push_str("<td class=\"pass\">pass</td>"),
                    Some(_) => h.push_str("<td class=\"fail\">fail</td>"),
                    None => h.push_str("<td>–</td>"),
                }
            }
            let _ = writeln!(h, "<td class=\"l\"><code>{}</code></td></tr>", esc(&r.spec));
        }
        h.push_str("</table>\n<h2>Key signals</h2>\n");
        if overlay_svg.is_empty() {
            h.push_str("<p>No candidate was scored.</p>\n");
        } else {
            h.push_str(overlay_svg);
            h.push('\n');
        }
        h.push_str("<h2>Criteria</h2>\n<p>Green: the candidate meets every constraint; red: it fails one.</p>\n");
        for c in &crit {
            h.push_str(&self.bars(c));
        }
        h.push_str("</body></html>\n");
        h
    }

    /// A horizontal bar chart of one criterion over the scored candidates (inline SVG).
    fn bars(&self, crit: &str) -> String {
        let rows: Vec<(&Row, f64)> = self
            .ranked()
            .into_iter()
            .filter(|r| r.status == Status::Ok)
            .filter_map(|r| r.criteria.get(crit).copied().flatten().map(|v| (r, v)))
            .collect();
        let mut s = format!("<h3>{}</h3>\n", esc(crit));
        if rows.is_empty() {
            s.push_str("<p>Not defined for any candidate.</p>\n");
            return s;
        }
        let (label_w, bar_w, h) = (220.0, 420.0, 22.0);
        let lo = rows.iter().map(|r| r.1).fold(0.0f64, f64::min);
        let hi = rows.iter().map(|r| r.1).fold(0.0f64, f64::max);
        let span = (hi - lo).max(1e-300);
        let zero = label_w + (0.0 - lo) / span * bar_w;
        let height = h * rows.len() as f64 + 10.0;
        let _ = writeln!(
            s,
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{height}\" font-family=\"sans-serif\" font-size=\"12\">",
            label_w + bar_w + 120.0
        );
        for (k, (r, v)) in rows.iter().enumerate() {
            let y = 5.0 + k as f64 * h;
            let x1 = label_w + (v - lo) / span * bar_w;
            let (x, w) = if x1 >= zero {
                (zero, x1 - zero)
            } else {
                (x1, zero - x1)
            };
            let colour = if r.pass { "#3a9d3a" } else { "#d04040" };
            let _ = writeln!(
                s,
                "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text><rect x=\"{x:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{colour}\"/><text x=\"{:.1}\" y=\"{}\">{}</text>",
                label_w - 6.0,
                y + 15.0,
                esc(&r.name),
                y + 3.0,
                w.max(0.5),
                h - 6.0,
                label_w + bar_w + 6.0,
                y + 15.0,
                num(Some(*v))
            );
        }
        s.push_str("</svg>\n");
        s
    }
}

fn status_text(s: Status) -> &'static str {
    match s {
        Status::Ok => "ok",
        Status::Refused => "refused",
        Status::Failed => "failed",
    }
}

fn num(v: Option<f64>) -> String {
    match v {
        None => "–".into(),
        Some(v) if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e5) => format!("{v:.4e}"),
        Some(v) => format!("{v:.5}"),
    }
}

fn csv_cell(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Scores one trace: each criterion over the rows whose cycle is in `[start, end)`, every
/// constraint, and the limit trips (a note) when the trace has `flags.limit`.
pub fn score(summary: &Summary, trace: &Trace, window: [u64; 2], dt: f64) -> Scored {
    let cycle = trace.cycle().unwrap_or(&[]);
    let lo = cycle.partition_point(|&c| (c as u64) < window[0]);
    let hi = cycle.partition_point(|&c| (c as u64) < window[1]);
    let col = |s: &str| trace.col(s).map(|c| &c[lo..hi.max(lo)]);
    let mut values = BTreeMap::new();
    for (name, c) in &summary.criteria {
        let v = c.eval(&col, dt);
        values.insert(name.clone(), if v.is_nan() { None } else { Some(v) });
    }
    let checks: Vec<Check> = summary
        .constraints
        .iter()
        .map(|c| Check {
            constraint: c.describe(),
            pass: c.holds(
                values
                    .get(&c.criterion)
                    .copied()
                    .flatten()
                    .unwrap_or(f64::NAN),
            ),
        })
        .collect();
    let pass = checks.iter().all(|c| c.pass);
    let flagged = |c: Option<&[f64]>| {
        c.map_or(vec![false; hi - lo], |c| {
            c.iter().map(|&v| v >= 0.5).collect()
        })
    };
    let (m, f) = (flagged(col("flags.miss")), flagged(col("flags.fallback")));
    let bad_rows = m.iter().zip(&f).filter(|(a, b)| **a || **b).count() as u64;
    let disturbed = (window[1] - window[0]).saturating_sub((hi - lo) as u64) + bad_rows;
    let trips = crate::criteria::limit_trips(col(crate::criteria::LIMIT_COLUMN));
    let failure = (hi <= lo).then(|| {
        format!(
            "the trace has no row in the scored cycles {}..{}",
            window[0], window[1]
        )
    });
    // A trip that stopped the run (SafeStop) failed it already; one that let it go on (a
    // Warn, a Passive load) is reported beside the scores.
    let note = (trips > 0.0)
        .then(|| format!("the rig's limit tripped in {trips} cycles of the scored window"));
    Scored {
        criteria: values,
        checks,
        pass,
        failure,
        note,
        disturbed,
    }
}

/// What [`score`] gives.
pub struct Scored {
    /// Every criterion.
    pub criteria: BTreeMap<String, Option<f64>>,
    /// Every constraint.
    pub checks: Vec<Check>,
    /// Whether every constraint holds.
    pub pass: bool,
    /// Why the candidate failed (no rows in its window), if it did.
    pub failure: Option<String>,
    /// What else to report: a limit that tripped in the window without ending the run.
    pub note: Option<String>,
    /// Cycles of the window that missed, ran the fallback or have no row.
    pub disturbed: u64,
}
