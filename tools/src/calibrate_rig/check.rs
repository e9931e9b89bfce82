//! `hil calibrate-rig --check CALIBRATED.ron`: the first step again (shaft off, both motors
//! alone, shorter), each motor fitted with the file's Kt, and J, B, T_c compared with the
//! file's: a figure has moved when it differs by more than 3 × √(σ_file² + σ_run²). Kt itself
//! needs the disc and is not re-checked; a change of Kt shows as J, B and T_c moving together.

use super::fit::MotorFit;
use super::write::Figures;
use serde::Serialize;

/// One figure compared.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Compared {
    /// `actuator.j`, `load_motor.coulomb`, ...
    pub name: String,
    /// The calibrated file's value, SI.
    pub file: f64,
    /// Its uncertainty (1σ).
    pub file_std: f64,
    /// This run's value, SI.
    pub now: f64,
    /// Its uncertainty (1σ).
    pub now_std: f64,
    /// |now − file| / √(σ_file² + σ_run²).
    pub sigmas: f64,
    /// True when `sigmas` exceeds [`LIMIT_SIGMAS`].
    pub moved: bool,
}

/// How many combined standard uncertainties a figure may move before it counts as moved.
pub const LIMIT_SIGMAS: f64 = 3.0;

/// Compares this run's fits `[actuator, load motor]` (made with the file's Kt) with the
/// file's figures.
pub fn compare(file: &[Figures; 2], run: &[MotorFit; 2]) -> Vec<Compared> {
    let mut out = Vec::new();
    for (k, motor) in ["actuator", "load_motor"].iter().enumerate() {
        for (name, v, s) in &file[k] {
            let now = match name.as_str() {
                "j" => run[k].j,
                "b" => run[k].b,
                "coulomb" => run[k].coulomb,
                _ => continue,
            };
            let sig = (s * s + now.std * now.std).sqrt();
            let sigmas = (now.value - v).abs() / sig;
            out.push(Compared {
                name: format!("{motor}.{name}"),
                file: *v,
                file_std: *s,
                now: now.value,
                now_std: now.std,
                sigmas,
                moved: sigmas.is_nan() || sigmas > LIMIT_SIGMAS,
            });
        }
    }
    out
}

/// The table `--check` prints.
pub fn text(c: &[Compared]) -> String {
    let mut s = format!(
        "{:<20} {:>13} {:>11} {:>13} {:>11} {:>7}\n",
        "figure", "file", "± σ", "now", "± σ", "σ off"
    );
    for x in c {
        s += &format!(
            "{:<20} {:>13.5e} {:>11.2e} {:>13.5e} {:>11.2e} {:>7.2}{}\n",
            x.name,
            x.file,
            x.file_std,
            x.now,
            x.now_std,
            x.sigmas,
            if x.moved { "  MOVED" } else { "" }
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::estimate::Value;

    #[test]
    fn a_figure_moves_beyond_three_sigma() {
        let file: [Figures; 2] = [
            vec![("j".into(), 3.2e-6, 1e-8), ("kt".into(), 0.0373, 1e-4)],
            vec![("b".into(), 2.0e-6, 2e-8)],
        ];
        let fit = |j: f64, b: f64| MotorFit {
            kt_assumed: 0.0373,
            j: Value::new(j, 1e-8),
            b: Value::new(b, 2e-8),
            coulomb: Value::new(4e-3, 1e-5),
            filled: 0,
            fallback: 0,
            left_out: 0,
        };
        let c = compare(&file, &[fit(3.22e-6, 0.0), fit(0.0, 2.2e-6)]);
        assert_eq!(c.len(), 2);
        assert!(!c[0].moved, "{c:?}");
        assert!(c[1].moved && c[1].name == "load_motor.b", "{c:?}");
    }
}
