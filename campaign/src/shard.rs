//! Spreading a campaign over machines: `--shard I/N` takes the candidates whose index k
//! has k mod N = I (I from 0 to N − 1), and [`merge`] joins the partial summaries of the
//! shards into one, ranks recomputed.

use crate::report::Summary;
use std::path::{Path, PathBuf};

/// Which candidates a run takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 0-based.
    pub index: usize,
    /// Shards in all (1: the whole campaign).
    pub count: usize,
}

impl Shard {
    /// The whole campaign.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `I/N` (0 ≤ I < N); else the sentence saying what is valid.
    pub fn parse(s: &str) -> Result<Shard, String> {
        let bad = || {
            format!(
                "--shard {s:?} must be I/N with 0 ≤ I < N (0-based), e.g. 0/4 … 3/4 for four shards"
            )
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (i, n): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if n == 0 || i >= n {
            return Err(bad());
        }
        Ok(Shard { index: i, count: n })
    }

    /// Whether candidate `k` is this shard's.
    pub fn takes(&self, k: usize) -> bool {
        k % self.count == self.index
    }

    /// `I/N`, or `None` for the whole campaign.
    pub fn label(&self) -> Option<String> {
        (self.count > 1).then(|| format!("{}/{}", self.index, self.count))
    }
}

/// Reads the partial summaries in `dirs` (each a folder with `summary.json`) and joins them
/// into one summary of the whole campaign, ranks recomputed; the traces' paths point into
/// the shards' folders. Error: one sentence (bad input: a missing summary, shards of other
/// campaigns, a candidate in two shards).
pub fn merge(dirs: &[PathBuf]) -> Result<Summary, String> {
    let mut merged: Option<Summary> = None;
    for d in dirs {
        let file = d.join("summary.json");
        let text = std::fs::read_to_string(&file).map_err(|e| {
            format!(
                "{}: cannot read ({e}); give folders written by `hil campaign --shard`",
                file.display()
            )
        })?;
        let mut s: Summary = serde_json::from_str(&text)
            .map_err(|e| format!("{}: not a campaign summary ({e})", file.display()))?;
        let abs = std::fs::canonicalize(d).unwrap_or_else(|_| d.clone());
        for r in s.rows.iter_mut() {
            if let Some(t) = &r.trace
                && Path::new(t).is_relative()
            {
                r.trace = Some(abs.join(t).display().to_string());
            }
        }
        match &mut merged {
            None => merged = Some(s),
            Some(m) => {
                if m.campaign != s.campaign
                    || m.candidates != s.candidates
                    || m.criteria != s.criteria
                    || m.constraints != s.constraints
                    || m.rank_by != s.rank_by
                    || m.mode != s.mode
                {
                    return Err(format!(
                        "{}: a summary of another campaign (or mode, criteria, ranking) than {}; merge the shards of one campaign",
                        file.display(),
                        dirs[0].join("summary.json").display()
                    ));
                }
                for r in s.rows {
                    if m.rows.iter().any(|x| x.index == r.index) {
                        return Err(format!(
                            "{}: candidate `{}` is in two of the summaries; give each shard once",
                            file.display(),
                            r.name
                        ));
                    }
                    m.rows.push(r);
                }
            }
        }
    }
    let mut m = merged.ok_or("give at least one folder to merge")?;
    m.rows.sort_by_key(|r| r.index);
    m.shard = None;
    m.rank();
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_split_the_candidates_and_cover_them_once() {
        let s = Shard::parse("1/3").unwrap();
        let taken: Vec<usize> = (0..7).filter(|&k| s.takes(k)).collect();
        assert_eq!(taken, vec![1, 4]);
        let all: usize = (0..3)
            .map(|i| {
                (0..7)
                    .filter(|&k| Shard { index: i, count: 3 }.takes(k))
                    .count()
            })
            .sum();
        assert_eq!(all, 7);
        assert!(Shard::parse("3/3").is_err());
        assert!(Shard::parse("x").is_err());
        assert_eq!(Shard::ALL.label(), None);
    }
}
