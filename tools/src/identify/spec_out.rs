//! The identified load as a load spec (RON) that `LoadModel` and rig files take as they
//! are: `Inertia(j, b)`, or `Sum([Inertia(j, b), Friction(coulomb: ..)])` when there is
//! Coulomb friction. Comment lines above it say where it came from, what it describes,
//! every figure's uncertainty, whether it is reliable, and the shaft stiffness when one was
//! fitted (that belongs to the rig file's `coupling`, not to the load).

use std::path::Path;

use hil_models::load::LoadSpec;
use hil_models::params::parse_validated;

use super::report::Identification;

/// The load spec of an identification and its file text; an error (one sentence) when
/// the figures make no physical load (a non-positive inertia).
pub fn load_spec(id: &Identification) -> Result<(LoadSpec, String), String> {
    let (j, b, c) = (&id.j, &id.b, &id.coulomb);
    if !(j.value.is_finite() && j.value > 0.0) {
        return Err(format!(
            "the identified inertia {:.4e} kg·m² is not positive, so there is no load spec to write",
            j.value
        ));
    }
    let mut notes = Vec::new();
    let mut non_negative = |name: &str, v: f64| {
        if v < 0.0 {
            notes.push(format!("{name} = {v:.3e} was negative and is written as 0"));
            0.0
        } else {
            v
        }
    };
    let bv = non_negative("B", b.value);
    let cv = non_negative("Coulomb", c.value);
    let mut text = format!(
        "// Identified by `hil identify` from {}.\n// What it describes: {}.\n",
        id.source.trace, id.identified
    );
    for (name, f) in id.figures() {
        text += &format!(
            "// {name} = {:.5e} ± {:.2e} {}{}\n",
            f.value,
            f.std,
            f.unit,
            if f.reliable {
                String::new()
            } else {
                format!("  UNRELIABLE: {}", f.reasons.join("; "))
            }
        );
    }
    text += &format!("// Method: {}.\n", id.method);
    if let (Some(k), Some(d)) = (&id.ks, &id.shaft_damping) {
        text += &format!(
            "// Shaft (for the rig file's coupling): Flexible(ks: {:.6e}, damping: {:.3e}).\n",
            k.value,
            d.value.max(0.0)
        );
    }
    for n in &notes {
        text += &format!("// Note: {n}.\n");
    }
    if !id.reliable {
        text += "// UNRELIABLE: check the reasons above before emulating this load.\n";
    }
    let inertia = format!("Inertia(j: {:.6e}, b: {:.6e})", j.value, bv);
    if cv > 0.0 {
        text += &format!(
            "Sum([\n    {inertia},\n    Friction(coulomb: {cv:.6e}), // tanh-regularised at 0.01 rad/s\n])\n"
        );
    } else {
        text += &format!("{inertia}\n");
    }
    let spec: LoadSpec = parse_validated(&text, Path::new("identified load"))
        .map_err(|e| format!("the load spec written would not read back ({e})"))?;
    Ok((spec, text))
}
