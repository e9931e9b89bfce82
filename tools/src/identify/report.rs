//! The result of an identification: the figures (each `value ± std` with its method and
//! whether it can be trusted), every estimator's own numbers, the measured response, and
//! the text `hil identify` prints. Serialised as the `--json` report.

use serde::Serialize;

use super::asymptote::Asymptote;
use super::estimate::Value;
use super::frf::FrfPoint;
use super::least_squares::TimeFit;
use super::plateaus::{Plateau, PlateauFit};
use super::two_mass::TwoMass;
use super::voltage_route::VoltageRoute;
use crate::plot::sig;

/// One identified figure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Figure {
    /// Best estimate, in `unit`.
    pub value: f64,
    /// Standard uncertainty (1σ), in `unit`.
    pub std: f64,
    /// SI unit.
    pub unit: &'static str,
    /// How it was obtained.
    pub method: String,
    /// False when the data do not support a confident number (see `reasons`).
    pub reliable: bool,
    /// Why it is unreliable (empty when reliable).
    pub reasons: Vec<String>,
}

impl Figure {
    /// A figure from a value, marked reliable until a check says otherwise.
    pub fn new(v: Value, unit: &'static str, method: impl Into<String>) -> Figure {
        Figure {
            value: v.value,
            std: v.std,
            unit,
            method: method.into(),
            reliable: true,
            reasons: Vec::new(),
        }
    }

    /// Marks the figure unreliable for `reason`.
    pub fn distrust(&mut self, reason: impl Into<String>) {
        self.reliable = false;
        self.reasons.push(reason.into());
    }

    /// The value and its uncertainty.
    pub fn val(&self) -> Value {
        Value::new(self.value, self.std)
    }
}

/// The sampling and columns a report was made from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Source {
    /// The trace.
    pub trace: String,
    /// Rows used.
    pub rows: usize,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Length of the record used, s.
    pub duration_s: f64,
    /// Where the angle came from.
    pub angle: String,
    /// Current column and its timing.
    pub current: String,
    /// Torque constant used, N·m/A.
    pub kt: f64,
}

/// Everything on the shaft, before anything is subtracted.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Totals {
    /// Inertia, kg·m².
    pub j: Value,
    /// Viscous friction, N·m·s/rad.
    pub b: Value,
    /// Coulomb friction, N·m.
    pub coulomb: Value,
}

/// The numbers of every estimator that ran.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Estimates {
    /// How the frequency response was measured (H1 or stepped-sine fits), and its size.
    pub frf_method: String,
    /// Time-domain least squares (the final one, at its band).
    pub least_squares: Option<TimeFit>,
    /// Plateaus found.
    pub plateaus: Vec<Plateau>,
    /// Friction from the plateaus.
    pub plateau_fit: Option<PlateauFit>,
    /// Inertia from the high-frequency asymptote (rigid shaft).
    pub hf_asymptote: Option<Asymptote>,
    /// Two-mass fit (flexible shaft).
    pub two_mass: Option<TwoMass>,
    /// The paper's route under voltage drive.
    pub voltage_route: Option<VoltageRoute>,
}

/// The result of `hil identify`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Identification {
    /// What was analysed.
    pub source: Source,
    /// What the figures describe: the load alone (known parts subtracted) or the whole
    /// drivetrain.
    pub identified: String,
    /// Inertia, kg·m².
    pub j: Figure,
    /// Viscous friction, N·m·s/rad.
    pub b: Figure,
    /// Coulomb friction, N·m.
    pub coulomb: Figure,
    /// Shaft stiffness, N·m/rad (flexible shaft only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ks: Option<Figure>,
    /// Shaft damping, N·m·s/rad (flexible shaft only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shaft_damping: Option<Figure>,
    /// The methods behind the figures, in one line.
    pub method: String,
    /// True when every figure is reliable.
    pub reliable: bool,
    /// Things worth knowing (disagreements between methods, dropped terms).
    pub warnings: Vec<String>,
    /// Everything on the shaft.
    pub total: Totals,
    /// Per-estimator numbers.
    pub estimates: Estimates,
    /// Measured response, speed per current (rad/s per A).
    pub frf: Vec<FrfPoint>,
    /// Measured response, speed per drive voltage (rad/s per V), with `--voltage`.
    pub voltage_frf: Vec<FrfPoint>,
}

impl Identification {
    /// The figures by name, in report order.
    pub fn figures(&self) -> Vec<(&'static str, &Figure)> {
        let mut v = vec![("J", &self.j), ("B", &self.b), ("Coulomb", &self.coulomb)];
        if let Some(k) = &self.ks {
            v.push(("K_s", k));
        }
        if let Some(c) = &self.shaft_damping {
            v.push(("c", c));
        }
        v
    }

    /// The text `hil identify` prints.
    pub fn text(&self) -> String {
        let s = &self.source;
        let mut out = format!(
            "{}: {} rows at {} Hz ({} s); {}; current `{}`, Kt = {} N·m/A\nidentified: {}\n\n",
            s.trace,
            s.rows,
            sig(s.rate_hz, 6),
            sig(s.duration_s, 5),
            s.angle,
            s.current,
            sig(s.kt, 5),
            self.identified
        );
        for (name, f) in self.figures() {
            let rel = if f.value != 0.0 {
                format!(" ({:.2} %)", 100.0 * f.std / f.value.abs())
            } else {
                String::new()
            };
            out += &format!(
                "{name:>8} = {:.5e} ± {:.2e} {}{rel}{}\n",
                f.value,
                f.std,
                f.unit,
                if f.reliable { "" } else { "  UNRELIABLE" }
            );
            out += &format!("{:>10}{}\n", "", f.method);
            for r in &f.reasons {
                out += &format!("{:>10}unreliable: {r}\n", "");
            }
        }
        let t = &self.total;
        out += &format!(
            "\nwhole drivetrain: J = {:.5e} ± {:.2e} kg·m², B = {:.5e} ± {:.2e} N·m·s/rad, Coulomb = {:.5e} ± {:.2e} N·m\n",
            t.j.value, t.j.std, t.b.value, t.b.std, t.coulomb.value, t.coulomb.std
        );
        let e = &self.estimates;
        out += &format!("frequency response: {}\n", e.frf_method);
        if let Some(ls) = &e.least_squares {
            out += &format!(
                "least squares (0–{} Hz, {} rows): J = {:.5e} ± {:.1e}, B = {:.4e} ± {:.1e}, Coulomb = {:.4e} ± {:.1e}, residual {:.1} % of the torque\n",
                sig(ls.band_hz, 4),
                ls.rows,
                ls.j.value,
                ls.j.std,
                ls.b.value,
                ls.b.std,
                ls.coulomb.value,
                ls.coulomb.std,
                100.0 * ls.residual_ratio
            );
        }
        if let Some(p) = &e.plateau_fit {
            out += &format!(
                "plateaus ({}): B = {:.4e} ± {:.1e}, Coulomb = {:.4e} ± {:.1e}{}, χ²/dof = {:.2}\n",
                e.plateaus.len(),
                p.b.value,
                p.b.std,
                p.coulomb.value,
                p.coulomb.std,
                p.offset
                    .map(|o| format!(", offset {:.2e} ± {:.1e} N·m", o.value, o.std))
                    .unwrap_or_default(),
                p.chi2_red
            );
        }
        if let Some(a) = &e.hf_asymptote {
            out += &format!(
                "high-frequency asymptote ({}–{} Hz, {} points, median coherence {:.3}): J = {:.5e} ± {:.1e}\n",
                sig(a.band_hz.0, 4),
                sig(a.band_hz.1, 4),
                a.points,
                a.median_coherence,
                a.j.value,
                a.j.std
            );
        }
        if let Some(m) = &e.two_mass {
            out += &format!(
                "two-mass fit ({} points, χ²/dof {:.2}): J₁ = {:.4e} ± {:.1e}, J₂ = {:.4e} ± {:.1e}, K_s = {:.4e} ± {:.1e}, antiresonance {:.2} Hz, resonance {:.2} Hz\n",
                m.points,
                m.chi2_red,
                m.j1.value,
                m.j1.std,
                m.j2.value,
                m.j2.std,
                m.ks.value,
                m.ks.std,
                m.f_anti_hz,
                m.f_res_hz
            );
        }
        if let Some(v) = &e.voltage_route {
            out += &format!(
                "paper's route (voltage drive, {} points): f_n = {:.3} Hz, ζ = {:.4}, J = {:.4e} ± {:.1e}, B = {:.3e} ± {:.1e}\n",
                v.points, v.f_n_hz.value, v.zeta.value, v.j.value, v.j.std, v.b.value, v.b.std
            );
        }
        for w in &self.warnings {
            out += &format!("warning: {w}\n");
        }
        out += if self.reliable {
            "result: reliable\n"
        } else {
            "result: UNRELIABLE — see the reasons above; do not emulate these numbers as they are\n"
        };
        out
    }
}
