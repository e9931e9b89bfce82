//! The samples an identification works on, taken from a trace: uniform sampling, the
//! current (A), the angle (rad; from an angle column in rad or encoder counts, or a speed
//! column integrated), optionally the drive voltage. Every problem is an input error that
//! names the file, line and column (or the argument) and what would be valid.

use std::f64::consts::PI;

use crate::error::ToolError;
use crate::trace::Trace;

/// Fewest samples an identification accepts.
pub const MIN_ROWS: usize = 1000;
/// Shortest record an identification accepts, s.
pub const MIN_DURATION: f64 = 2.0;

/// Which columns hold what, and the sampling when there is no time column.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Columns {
    /// Current column, A.
    pub current: String,
    /// Angle column (rad, or counts with `counts_per_rev`).
    pub angle: Option<String>,
    /// Speed column, rad/s (integrated to an angle).
    pub speed: Option<String>,
    /// Drive voltage column (V at the amplifier input), for the paper's route.
    pub voltage: Option<String>,
    /// Counts per revolution when the angle column holds encoder counts.
    pub counts_per_rev: Option<f64>,
    /// Counts per revolution of the rig file's encoder (used for an integer angle column
    /// when `counts_per_rev` is not given).
    pub rig_counts_per_rev: Option<f64>,
    /// Sampling rate, Hz, when the trace has no `t` (or to check it).
    pub rate_hz: Option<f64>,
    /// Time dropped from the start, s.
    pub skip: f64,
    /// Time after which rows are dropped, s from the first row (none = to the end).
    pub until: Option<f64>,
}

/// The samples of an identification.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Where they came from (the trace path).
    pub source: String,
    /// Sample period, s.
    pub dt: f64,
    /// Current, A.
    pub current: Vec<f64>,
    /// Angle, rad.
    pub theta: Vec<f64>,
    /// Drive voltage, V at the amplifier input.
    pub voltage: Option<Vec<f64>>,
    /// How the angle was obtained (for the report).
    pub angle_note: String,
    /// Time of the first sample used, s (model time of the trace).
    pub t0: f64,
}

impl Record {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.theta.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.theta.is_empty()
    }

    /// Takes the record from `tr` as `c` says.
    pub fn from_trace(tr: &Trace, c: &Columns) -> Result<Record, ToolError> {
        let path = tr.path().display().to_string();
        if let Some(r) = c.rate_hz
            && !(r.is_finite() && r > 0.0)
        {
            return Err(ToolError::Input(format!(
                "--rate-hz {r} is not valid; give the sampling rate in Hz, e.g. 1000."
            )));
        }
        if let Some(n) = c.counts_per_rev
            && !(n.is_finite() && n > 0.0)
        {
            return Err(ToolError::Input(format!(
                "--counts-per-rev {n} is not valid; give the encoder's counts per revolution, e.g. 2000 (500 lines × 4)."
            )));
        }
        if !(c.skip.is_finite() && c.skip >= 0.0) {
            return Err(ToolError::Input(format!(
                "--skip {} is not valid; give a non-negative time in s.",
                c.skip
            )));
        }
        // Sampling: the `t` column, checked against --rate-hz when both are there.
        let (dt, times) = match (tr.col(crate::trace::TIME), c.rate_hz) {
            (Some(_), rate) => {
                let dt = tr.dt()?;
                let t = tr.time()?;
                for k in 1..t.len() {
                    let step = t[k] - t[k - 1];
                    if (step - dt).abs() > 0.01 * dt {
                        return Err(ToolError::Input(format!(
                            "{path}:{}:{}: the time step is {step} s here but {dt} s elsewhere; identification needs uniformly sampled rows (a lockstep run, or a realtime run without lost rows).",
                            tr.line_of_row(k),
                            tr.column_number(crate::trace::TIME)
                        )));
                    }
                }
                if let Some(r) = rate
                    && ((1.0 / dt) / r - 1.0).abs() > 0.01
                {
                    return Err(ToolError::Input(format!(
                        "--rate-hz {r} disagrees with the trace's `t` column, which steps by {dt} s ({} Hz); drop --rate-hz or fix it.",
                        1.0 / dt
                    )));
                }
                (dt, t.to_vec())
            }
            (None, Some(r)) => (1.0 / r, (0..tr.len()).map(|k| k as f64 / r).collect()),
            (None, None) => {
                return Err(ToolError::Input(format!(
                    "{path}:1:1: the trace has no time column `t`; give the sampling rate with --rate-hz HZ."
                )));
            }
        };
        let t_first = times[0];
        let rows: Vec<usize> = (0..tr.len())
            .filter(|&k| {
                let rel = times[k] - t_first;
                rel >= c.skip - 0.5 * dt && c.until.is_none_or(|u| rel <= u + 0.5 * dt)
            })
            .collect();
        let pick = |name: &str| -> Result<Vec<f64>, ToolError> {
            let col = tr.require(name)?;
            let mut out = Vec::with_capacity(rows.len());
            for &k in &rows {
                let v = col[k];
                if !v.is_finite() {
                    return Err(ToolError::Input(format!(
                        "{path}:{}:{}: `{name}` is {v} at t = {} s; identification needs gap-free samples (record in lockstep, or cut the record with --skip/--until).",
                        tr.line_of_row(k),
                        tr.column_number(name),
                        times[k]
                    )));
                }
                out.push(v);
            }
            Ok(out)
        };
        let current = pick(&c.current)?;
        let (theta, angle_note) = match (&c.angle, &c.speed) {
            (Some(a), None) => {
                let v = pick(a)?;
                let integer = v.iter().all(|x| x.fract() == 0.0);
                match (c.counts_per_rev, c.rig_counts_per_rev) {
                    (Some(n), _) => (
                        v.iter().map(|x| x * 2.0 * PI / n).collect(),
                        format!("angle `{a}` in encoder counts, {n} per revolution"),
                    ),
                    (None, Some(n)) if integer => (
                        v.iter().map(|x| x * 2.0 * PI / n).collect(),
                        format!(
                            "angle `{a}` in encoder counts, {n} per revolution (the rig file's encoder)"
                        ),
                    ),
                    (None, None) if integer && v.iter().any(|x| x.abs() > 100.0) => {
                        return Err(ToolError::Input(format!(
                            "{path}:{}:{}: `{a}` holds only whole numbers up to {}: encoder counts, not radians; give --counts-per-rev N (e.g. 2000 for 500 lines × 4) or --rig RIGFILE.",
                            tr.line_of_row(rows[0]),
                            tr.column_number(a),
                            v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
                        )));
                    }
                    _ => (v, format!("angle `{a}` in rad")),
                }
            }
            (None, Some(s)) => {
                let w = pick(s)?;
                let mut th = Vec::with_capacity(w.len());
                let mut acc = 0.0;
                for k in 0..w.len() {
                    if k > 0 {
                        acc += 0.5 * (w[k] + w[k - 1]) * dt;
                    }
                    th.push(acc);
                }
                (th, format!("speed `{s}` in rad/s, integrated to an angle"))
            }
            _ => {
                return Err(ToolError::Input(
                    "give exactly one of --angle COL and --speed COL.".into(),
                ));
            }
        };
        let voltage = c.voltage.as_deref().map(pick).transpose()?;
        let n = theta.len();
        let duration = n as f64 * dt;
        if n < MIN_ROWS || duration < MIN_DURATION {
            return Err(ToolError::Input(format!(
                "{path}:{}:1: {n} rows ({duration:.3} s) remain{}, but identification needs at least {MIN_ROWS} rows covering {MIN_DURATION} s; record a longer run (plateaus of about 1 s in both directions and 10 s of excitation work well).",
                tr.line_of_row(tr.len() - 1),
                if c.skip > 0.0 || c.until.is_some() {
                    " after --skip/--until"
                } else {
                    ""
                }
            )));
        }
        Ok(Record {
            source: path,
            dt,
            current,
            theta,
            voltage,
            angle_note,
            t0: rows.first().map_or(0.0, |&k| times[k]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::tests::TempFile;

    fn trace(text: &str) -> (TempFile, Trace) {
        let f = TempFile::with("rec.csv", text);
        let t = Trace::read(&f.0).unwrap();
        (f, t)
    }

    fn csv(rows: usize, with_t: bool) -> String {
        let mut s = String::from(if with_t {
            "t,i,count,w\n"
        } else {
            "i,count,w\n"
        });
        for k in 0..rows {
            let t = k as f64 * 1e-3;
            if with_t {
                s += &format!("{t},{},{},10\n", (t * 7.0).sin(), (t * 3000.0).floor());
            } else {
                s += &format!("{},{},10\n", (t * 7.0).sin(), (t * 3000.0).floor());
            }
        }
        s
    }

    fn cols() -> Columns {
        Columns {
            current: "i".into(),
            angle: Some("count".into()),
            counts_per_rev: Some(2000.0),
            ..Columns::default()
        }
    }

    #[test]
    fn counts_speed_and_rate() {
        let (_f, tr) = trace(&csv(2500, true));
        let r = Record::from_trace(&tr, &cols()).unwrap();
        assert_eq!(r.len(), 2500);
        assert!((r.dt - 1e-3).abs() < 1e-12);
        assert!((r.theta[2000] - 6000.0 * 2.0 * PI / 2000.0).abs() < 1e-9);
        // Counts without a scale: refused, naming the column and the fix.
        let e = Record::from_trace(
            &tr,
            &Columns {
                counts_per_rev: None,
                ..cols()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("--counts-per-rev"), "{e}");
        assert_eq!(e.exit_code(), 2);
        // Speed integrated: 10 rad/s for 1 s is 10 rad.
        let r = Record::from_trace(
            &tr,
            &Columns {
                angle: None,
                speed: Some("w".into()),
                ..cols()
            },
        )
        .unwrap();
        assert!((r.theta[1000] - 10.0).abs() < 1e-9);
        // No `t`: --rate-hz is required, then used.
        let (_g, tr2) = trace(&csv(2500, false));
        let e = Record::from_trace(&tr2, &cols()).unwrap_err();
        assert!(e.to_string().contains("--rate-hz"), "{e}");
        let r = Record::from_trace(
            &tr2,
            &Columns {
                rate_hz: Some(1000.0),
                ..cols()
            },
        )
        .unwrap();
        assert!((r.dt - 1e-3).abs() < 1e-15);
        // A rate that contradicts `t`.
        let e = Record::from_trace(
            &tr,
            &Columns {
                rate_hz: Some(500.0),
                ..cols()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("disagrees"), "{e}");
    }

    #[test]
    fn short_missing_and_nan_are_input_errors() {
        let (_f, tr) = trace(&csv(800, true));
        let e = Record::from_trace(&tr, &cols()).unwrap_err();
        assert!(e.to_string().contains("at least 1000 rows"), "{e}");
        let (_g, tr) = trace(&csv(2500, true));
        let e = Record::from_trace(
            &tr,
            &Columns {
                current: "rig.sensors.i1".into(),
                ..cols()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("no column `rig.sensors.i1`"), "{e}");
        let e = Record::from_trace(
            &tr,
            &Columns {
                skip: 1.0,
                ..cols()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("after --skip"), "{e}");
        let mut rows: Vec<String> = csv(2500, true).lines().map(String::from).collect();
        rows[100] = "0.099,NaN,297,10".into();
        let (_h, tr) = trace(&(rows.join("\n") + "\n"));
        let e = Record::from_trace(&tr, &cols()).unwrap_err();
        assert!(
            e.to_string().contains(":101:2:") && e.to_string().contains("gap-free"),
            "{e}"
        );
    }
}
