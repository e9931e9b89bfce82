//! The reference disc: a part of known inertia that fixes the absolute torque scale of a
//! calibration (current and speed alone give J/Kt, B/Kt, T_c/Kt).
//!
//! ```ron
//! ReferenceDisc(
//!     mass: 0.0339,      // kg
//!     diameter: 0.040,   // m
//!     bore: 0.004,       // m (optional, default 0)
//!     mass_std: 1e-4,    // kg (optional)
//!     diameter_std: 2e-5 // m (optional)
//! )
//! ```
//!
//! J = m (d² + d_b²) / 8 for a disc of outer diameter d with a bore d_b (solid: d_b = 0);
//! or `j` (kg·m²) given directly with `j_std`. Its relative uncertainty is
//! √((σ_m/m)² + (2 d σ_d / (d² + d_b²))²).

use crate::error::ToolError;
use hil_models::params::{FieldError, ParamError, Validate, non_negative, positive};
use serde::Deserialize;
use std::path::Path;

/// A reference disc file (see the module documentation); SI units.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename = "ReferenceDisc")]
pub struct ReferenceDisc {
    /// Mass, kg.
    #[serde(default)]
    pub mass: Option<f64>,
    /// Outer diameter, m.
    #[serde(default)]
    pub diameter: Option<f64>,
    /// Bore diameter, m (default 0).
    #[serde(default)]
    pub bore: f64,
    /// Standard uncertainty of the mass, kg (default 0).
    #[serde(default)]
    pub mass_std: f64,
    /// Standard uncertainty of the diameter, m (default 0).
    #[serde(default)]
    pub diameter_std: f64,
    /// Inertia about the axis, kg·m², instead of mass and diameter.
    #[serde(default)]
    pub j: Option<f64>,
    /// Standard uncertainty of `j`, kg·m² (default 0).
    #[serde(default)]
    pub j_std: f64,
}

impl ReferenceDisc {
    /// Reads and checks a disc file; errors name the file, line and column.
    pub fn load(path: &Path) -> Result<ReferenceDisc, ToolError> {
        hil_models::params::load_validated(path)
            .map_err(|e: ParamError| ToolError::Input(e.to_string()))
    }

    /// The inertia and its standard uncertainty, kg·m².
    pub fn inertia(&self) -> (f64, f64) {
        if let Some(j) = self.j {
            return (j, self.j_std);
        }
        let (m, d) = (self.mass.unwrap_or(0.0), self.diameter.unwrap_or(0.0));
        let s = d * d + self.bore * self.bore;
        let j = m * s / 8.0;
        let rel = ((self.mass_std / m).powi(2) + (2.0 * d * self.diameter_std / s).powi(2)).sqrt();
        (j, j * rel)
    }
}

impl Validate for ReferenceDisc {
    fn validate(&self) -> Result<(), FieldError> {
        match (self.j, self.mass, self.diameter) {
            (Some(j), None, None) => {
                positive("j", j, "inertia of the disc in kg·m²")?;
                non_negative("j_std", self.j_std, "uncertainty of j in kg·m²")
            }
            (Some(_), _, _) => Err(FieldError::new(
                "j",
                "is given with `mass`/`diameter`; give either the inertia `j` or the mass and diameter it is computed from",
            )),
            (None, Some(m), Some(d)) => {
                positive("mass", m, "mass of the disc in kg")?;
                positive("diameter", d, "outer diameter in m")?;
                non_negative("bore", self.bore, "bore diameter in m")?;
                if self.bore >= d {
                    return Err(FieldError::new(
                        "bore",
                        format!(
                            "must be smaller than the diameter ({d} m), got {}",
                            self.bore
                        ),
                    ));
                }
                non_negative("mass_std", self.mass_std, "uncertainty of the mass in kg")?;
                non_negative(
                    "diameter_std",
                    self.diameter_std,
                    "uncertainty of the diameter in m",
                )
            }
            (None, None, _) => Err(FieldError::new(
                "mass",
                "is missing, so the disc has no inertia; give `mass` (kg) and `diameter` (m), or `j` (kg·m²)",
            )),
            (None, Some(_), None) => Err(FieldError::new(
                "diameter",
                "is missing, so the disc has no inertia; give `diameter` (m) with `mass`, or `j` (kg·m²)",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inertia_of_a_disc_and_missing_fields() {
        let d: ReferenceDisc = hil_models::params::parse_validated(
            "ReferenceDisc(mass: 0.1, diameter: 0.04, mass_std: 1e-3)",
            Path::new("d.ron"),
        )
        .unwrap();
        let (j, s) = d.inertia();
        assert!((j - 0.1 * 0.04 * 0.04 / 8.0).abs() < 1e-15);
        assert!((s / j - 0.01).abs() < 1e-12);
        for (src, field) in [
            ("ReferenceDisc(diameter: 0.04)", "mass"),
            ("ReferenceDisc(mass: 0.1)", "diameter"),
            ("ReferenceDisc(mass: 0.1, diameter: 0.04, j: 1e-6)", "j"),
            ("ReferenceDisc(j: -1e-6)", "j"),
        ] {
            let e = hil_models::params::parse_validated::<ReferenceDisc>(src, Path::new("d.ron"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("d.ron") && e.contains(field), "{src}: {e}");
        }
    }
}
