//! CALIBRATED.ron: the rig file the calibration started from, with each motor written
//! inline with its identified Kt (= Ke), J, B and Coulomb friction, each followed by its
//! uncertainty in a comment (`// kg·m² ± 2.1e-8 (1σ), calibrated`), and the other parts
//! as they were (a part given by path points to the same file from the new location).
//! [`uncertainties`] reads those comments back for `--check`.

use super::combine::{Calibrated, Calibration};
use crate::error::ToolError;
use hil_models::MotorParams;
use ron::value::RawValue;
use serde::Deserialize;
use std::path::{Component, Path, PathBuf};

/// The top-level fields of a rig file, as written.
#[derive(Deserialize)]
#[serde(rename = "RigParams")]
struct Spans<'a> {
    #[serde(borrow, default)]
    actuator: Option<&'a RawValue>,
    #[serde(borrow, default)]
    actuator_amp: Option<&'a RawValue>,
    #[serde(borrow, default)]
    coupling: Option<&'a RawValue>,
    #[serde(borrow, default)]
    load_motor: Option<&'a RawValue>,
    #[serde(borrow, default)]
    load_motor_amp: Option<&'a RawValue>,
    #[serde(borrow, default)]
    load: Option<&'a RawValue>,
    #[serde(borrow, default)]
    encoder: Option<&'a RawValue>,
    #[serde(borrow, default)]
    #[allow(dead_code)]
    noise: Option<&'a RawValue>,
    #[serde(borrow, default)]
    #[allow(dead_code)]
    integrator: Option<&'a RawValue>,
    #[serde(borrow, default)]
    #[allow(dead_code)]
    shaft: Option<&'a RawValue>,
}

/// Byte range of `raw` (trimmed) in `src`.
fn span(src: &str, raw: &RawValue) -> (usize, usize) {
    let t = raw.get_ron().trim();
    let start = (t.as_ptr() as usize).saturating_sub(src.as_ptr() as usize);
    (start, start + t.len())
}

fn spans<'a>(src: &'a str, file: &Path) -> Result<Spans<'a>, ToolError> {
    hil_models::params::ron_options()
        .from_str(src)
        .map_err(|e| ToolError::Input(hil_models::params::from_ron_error(&e, file).to_string()))
}

/// `target` relative to the folder `from` (both made absolute), or absolute if they share
/// no root.
fn relative(target: &Path, from: &Path) -> PathBuf {
    let abs = |p: &Path| clean(&std::path::absolute(p).unwrap_or(p.to_path_buf()));
    let (t, f) = (abs(target), abs(from));
    let tc: Vec<Component> = t.components().collect();
    let fc: Vec<Component> = f.components().collect();
    let common = tc.iter().zip(&fc).take_while(|(a, b)| a == b).count();
    if common == 0 {
        return t;
    }
    let mut out = PathBuf::new();
    for _ in common..fc.len() {
        out.push("..");
    }
    for c in &tc[common..] {
        out.push(c);
    }
    out
}

/// `p` with `.` and `..` folded away lexically.
fn clean(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

fn num(v: f64) -> String {
    format!("{v:.6e}")
}

/// The inline motor of a calibrated rig file, fields indented by `indent` + 4 spaces.
fn motor_text(m: &MotorParams, c: &Calibrated, indent: &str) -> String {
    let i = format!("{indent}    ");
    let cal = |name: &str, v: f64, unit: &str, std: f64| {
        format!(
            "{i}{name}: {}, // {unit} ± {:.3e} (1σ, {:.2} %), calibrated\n",
            num(v),
            std,
            100.0 * std / v.abs()
        )
    };
    let kept = |name: &str, v: f64, unit: &str| {
        format!(
            "{i}{name}: {}, // {unit} (rig file)\n",
            hil_models::params::fmt_num(v)
        )
    };
    let mut s = String::from("MotorParams(\n");
    s += &kept("r", m.r, "Ω");
    s += &kept("l", m.l, "H");
    s += &cal("kt", c.kt.value, "N·m/A", c.kt.std);
    s += &format!(
        "{i}ke: {}, // V·s/rad = Kt (SI units), calibrated\n",
        num(c.kt.value)
    );
    s += &cal("j", c.j.value, "kg·m²", c.j.std);
    s += &cal("b", c.b.value, "N·m·s/rad", c.b.std);
    s += &cal("coulomb", c.coulomb.value, "N·m", c.coulomb.std);
    s += &kept(
        "coulomb_speed",
        m.coulomb_speed,
        "rad/s, tanh regularisation",
    );
    s += &kept("i_max", m.i_max, "A");
    s += &kept("u_max", m.u_max, "V");
    s += indent;
    s += ")";
    s
}

/// The text of CALIBRATED.ron, to be written at `out`, from the rig file `rig` (its text
/// `src`, its motors `actuator`, `load_motor`) and the calibration; `header` goes on top as
/// comment lines.
pub fn calibrated_text(
    rig: &Path,
    src: &str,
    motors: (&MotorParams, &MotorParams),
    cal: &Calibration,
    out: &Path,
    header: &str,
) -> Result<String, ToolError> {
    let s = spans(src, rig)?;
    let (Some(act), Some(lm)) = (s.actuator, s.load_motor) else {
        return Err(ToolError::Input(format!(
            "{}: the rig file has no `load_motor`; a calibration needs both motors",
            rig.display()
        )));
    };
    let mut edits: Vec<(usize, usize, String)> = Vec::new();
    for (raw, m, c) in [
        (act, motors.0, &cal.actuator),
        (lm, motors.1, &cal.load_motor),
    ] {
        let (a, b) = span(src, raw);
        let line_start = src[..a].rfind('\n').map_or(0, |k| k + 1);
        let indent: String = src[line_start..a]
            .chars()
            .take_while(|c| c.is_whitespace())
            .collect();
        edits.push((a, b, motor_text(m, c, &indent)));
    }
    let rig_dir = rig.parent().unwrap_or(Path::new("."));
    let out_dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    for raw in [
        s.actuator_amp,
        s.coupling,
        s.load_motor_amp,
        s.load,
        s.encoder,
    ]
    .into_iter()
    .flatten()
    {
        let (a, b) = span(src, raw);
        if src[a..b].starts_with('"') {
            let rel: String = hil_models::params::ron_options()
                .from_str(&src[a..b])
                .map_err(|e| {
                    ToolError::Input(hil_models::params::from_ron_error(&e, rig).to_string())
                })?;
            let p = relative(&rig_dir.join(rel), out_dir);
            edits.push((a, b, format!("{:?}", p.display().to_string())));
        }
    }
    edits.sort_by_key(|e| e.0);
    let mut text: String = header.lines().map(|l| format!("// {l}\n")).collect();
    let mut at = 0;
    for (a, b, t) in edits {
        text += &src[at..a];
        text += &t;
        at = b;
    }
    text += &src[at..];
    Ok(text)
}

/// The calibrated figures of one motor as read back: (name, value, std) for `kt`, `j`,
/// `b`, `coulomb`.
pub type Figures = Vec<(String, f64, f64)>;

/// Reads the uncertainties a calibrated rig file carries in its comments, for the
/// actuator and the load motor; an error (exit 2) names the file and the motor or field
/// without them.
pub fn uncertainties(path: &Path, src: &str) -> Result<[Figures; 2], ToolError> {
    let s = spans(src, path)?;
    let mut out: [Figures; 2] = [Vec::new(), Vec::new()];
    for (k, (field, raw)) in [("actuator", s.actuator), ("load_motor", s.load_motor)]
        .into_iter()
        .enumerate()
    {
        let missing = |what: &str| {
            let at = raw.map_or(0, |r| span(src, r).0);
            let (l, c) = hil_models::params::line_col(src, at);
            ToolError::Input(format!(
                "{}:{l}:{c}: field `{field}`{what}; give a rig file written by `hil calibrate-rig`",
                path.display()
            ))
        };
        let Some(raw) = raw else {
            return Err(missing(" is missing"));
        };
        let (a, b) = span(src, raw);
        for line in src[a..b].lines() {
            let Some((code, comment)) = line.split_once("//") else {
                continue;
            };
            let Some((name, value)) = code.trim().trim_end_matches(',').split_once(':') else {
                continue;
            };
            let name = name.trim();
            if !["kt", "j", "b", "coulomb"].contains(&name) || !comment.contains("calibrated") {
                continue;
            }
            let std = comment
                .split_once('±')
                .and_then(|(_, r)| r.split_whitespace().next())
                .and_then(|x| x.parse::<f64>().ok());
            match (value.trim().parse::<f64>(), std) {
                (Ok(v), Some(s)) => out[k].push((name.to_string(), v, s)),
                _ => return Err(missing(&format!(".{name} has no value ± uncertainty"))),
            }
        }
        if out[k].len() != 4 {
            return Err(missing(
                " is not calibrated (no `kt`, `j`, `b`, `coulomb` with `± σ` comments)",
            ));
        }
    }
    Ok(out)
}
