//! The identification pipeline: from a [`Record`] to an [`Identification`].
//!
//! 1. **Excitation check**: the shaft must turn faster than the minimum speed and the
//!    current must vary; otherwise there is nothing to identify (an input error).
//! 2. **Frequency response** from current to speed over the longest stretch without a
//!    speed reversal: stepped-sine fits for a stepped sine, H1 at the lines of a multisine,
//!    else H1 per bin, each with coherence. When there is no such stretch, H1 over the whole
//!    record with the fitted Coulomb friction taken off the current (after step 3).
//! 3. **Time-domain least squares** over the band (rigid model).
//! 4. **Flexible shaft?** The response is compared with the rigid one of the fitted
//!    inertia; an antiresonance followed by a resonance means two masses. Then the least
//!    squares run again below a quarter of the antiresonance with the compliance term, and
//!    the two-mass model is fitted to the response.
//! 5. **Plateaus** give B and T_c when there are enough of them.
//! 6. **High-frequency asymptote** for J (rigid shaft), as a cross-check.
//! 7. **The paper's route** when a drive-voltage column and the motor constants are given.
//! 8. **Figures**: J from least squares (rigid) or J₂ of the two-mass fit (flexible); B
//!    and T_c from the plateaus (else least squares); K_s from the two-mass fit; the known
//!    parts of the rig file subtracted. Each figure is checked: its relative uncertainty,
//!    the residuals and coherence of the fit behind it, and the agreement of independent
//!    methods; a failed check marks it unreliable with the reason.

use super::asymptote::hf_inertia;
use super::estimate::{Value, median};
use super::frf::{difference_speed, h1, h1_lines, longest_run, multisine_lines};
use super::least_squares::{self, TimeFitError, TimeFitOptions};
use super::plateaus;
use super::prior::RigPrior;
use super::record::Record;
use super::report::{Estimates, Figure, Identification, Source, Totals};
use super::smoother::{edge_samples, kinematics};
use super::stepped::stepped_sine;
use super::timing::CurrentTiming;
use super::two_mass;
use super::voltage_route;
use crate::error::ToolError;

/// Largest relative uncertainty of a reliable inertia.
pub const MAX_REL_J: f64 = 0.05;
/// Largest relative uncertainty of reliable friction figures and stiffness.
pub const MAX_REL: f64 = 0.10;
/// A load part is also reliable when its uncertainty is below this share of the whole
/// drivetrain's figure (a load with almost no friction has a large relative uncertainty).
pub const MAX_REL_OF_TOTAL: f64 = 0.02;
/// Largest RMS residual of the time-domain fit, as a share of the RMS torque.
pub const MAX_RESIDUAL: f64 = 0.3;
/// Largest reduced χ² of the plateau and two-mass fits before the model is said not to fit.
pub const MAX_CHI2: f64 = 25.0;

/// How the frequency response is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum FrfMethod {
    /// Stepped-sine fits when the record is a stepped sine, H1 otherwise.
    #[default]
    Auto,
    /// H1 with coherence (Welch).
    H1,
    /// A sine fit per step of a stepped sine.
    Sine,
}

/// The settings of an identification (independent of where the record came from).
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// Current column's name (for the report).
    pub current_name: String,
    /// Actuator torque constant, N·m/A.
    pub kt: f64,
    /// What a current sample stands for.
    pub timing: CurrentTiming,
    /// Band of the time-domain fit, Hz.
    pub band_hz: f64,
    /// Speeds below this are not used (stiction, smoothed sign), rad/s.
    pub min_speed: f64,
    /// Coherence below which the response is not trusted.
    pub min_coherence: f64,
    /// How to measure the frequency response.
    pub frf: FrfMethod,
    /// The rig's known parts, to subtract.
    pub prior: Option<RigPrior>,
    /// Samples that are no clean measurement of the motion, one flag per sample of the
    /// record (e.g. filled in where a realtime run skipped cycles or lost rows): every fit
    /// leaves them out, the time-domain fit with its filters' start-up on either side
    /// ([`widened`]), the multisine's lines and the plateaus with their own margins. Empty
    /// (or all false): none, and the record is fitted exactly as without the field.
    pub gaps: Vec<bool>,
}

/// `gaps` widened by `guard` samples on either side; empty when it marks nothing, so that a
/// record without gaps takes exactly the path it took before gaps were known.
pub fn widened(gaps: &[bool], guard: usize) -> Vec<bool> {
    if !gaps.iter().any(|&g| g) {
        return Vec::new();
    }
    let n = gaps.len();
    let mut out = vec![false; n];
    for (k, _) in gaps.iter().enumerate().filter(|(_, g)| **g) {
        for v in &mut out[k.saturating_sub(guard)..(k + guard + 1).min(n)] {
            *v = true;
        }
    }
    out
}

/// Samples by which a gap is widened for the frequency response and the plateaus, whose
/// samples are raw (the speed a backward difference of the angle): the sample after it.
const RAW_GUARD: usize = 2;

fn input(msg: String) -> ToolError {
    ToolError::Input(msg)
}

/// Window length for H1: the longest of 4096…256 samples that gives at least 8 usable
/// windows (or the most windows).
fn choose_nseg(usable: &[bool]) -> usize {
    let mut best = (0, 256);
    for nseg in [4096usize, 2048, 1024, 512, 256] {
        let mut count = 0;
        let mut s = 0;
        while s + nseg <= usable.len() {
            if usable[s..s + nseg].iter().all(|&b| b) {
                count += 1;
            }
            s += nseg / 2;
        }
        if count >= 8 {
            return nseg;
        }
        if count > best.0 {
            best = (count, nseg);
        }
    }
    best.1
}

/// The samples the frequency response is measured over: the longest run of usable samples
/// (no speed reversal), without its first 0.5 s (the transient of whatever came before).
/// Windows elsewhere would hold the tails of steps and reversals, which a stationary
/// estimate takes for response.
fn excitation_stretch(usable: &[bool], dt: f64) -> Vec<bool> {
    let best = longest_run(usable);
    let from = (best.0 + (0.5 / dt).round() as usize).min(best.1);
    (0..usable.len()).map(|k| k >= from && k < best.1).collect()
}

/// The frequency response from `input` to `speed` over the `usable` samples: sine fits per
/// step of a stepped sine, H1 at the lines of a multisine, or H1 per bin; with the
/// method's description. `None` only when `method` is `Sine` and there is no stepped sine.
fn measure(
    input: &[f64],
    speed: &[f64],
    usable: &[bool],
    clean: &[bool],
    dt: f64,
    nseg: usize,
    method: FrfMethod,
) -> Option<(Vec<super::frf::FrfPoint>, String)> {
    // Usable and clean: the methods that need whole windows of uniform samples.
    let whole: Vec<bool> = if clean.is_empty() {
        usable.to_vec()
    } else {
        usable.iter().zip(clean).map(|(&u, &c)| u && c).collect()
    };
    let sine = match method {
        FrfMethod::H1 => Vec::new(),
        _ => stepped_sine(input, speed, &whole, dt),
    };
    if !sine.is_empty() {
        let k = sine.len();
        return Some((
            sine,
            format!("sine fit per step of a stepped sine ({k} steps)"),
        ));
    }
    if method == FrfMethod::Sine {
        return None;
    }
    let at_lines = multisine_lines(input, usable, dt).and_then(|l| {
        let spacing = l.windows(2).map(|w| w[1] - w[0]).fold(l[0], f64::min);
        let len = ((2.0 / spacing / dt).ceil() as usize).max(nseg);
        h1_lines(input, speed, usable, clean, dt, &l, len)
    });
    if let Some(h) = at_lines {
        let m = format!(
            "H1 with coherence at the {} lines of a multisine, joint sine fit over {} windows of {} samples",
            h.points.len(),
            h.windows,
            h.nseg
        );
        return Some((h.points, m));
    }
    Some(match h1(input, speed, &whole, dt, nseg) {
        Some(h) => {
            let m = format!(
                "H1 with coherence, {} Hann windows of {} samples, {} excited bins",
                h.windows,
                h.nseg,
                h.points.len()
            );
            (h.points, m)
        }
        None => (
            Vec::new(),
            "none: fewer than 2 windows without a speed reversal".into(),
        ),
    })
}

/// Runs the identification of `rec`.
pub fn analyse(rec: &Record, o: &FitOptions) -> Result<Identification, ToolError> {
    let dt = rec.dt;
    let n = rec.len();
    let src = &rec.source;
    if !(o.kt.is_finite() && o.kt > 0.0) {
        return Err(input(format!(
            "--kt {} is not valid; give the actuator's torque constant in N·m/A, e.g. 0.0373.",
            o.kt
        )));
    }
    if !(o.band_hz.is_finite() && o.band_hz > 0.0 && o.band_hz * dt < 0.45) {
        return Err(input(format!(
            "--band-hz {} is not valid; give a frequency in Hz between 0 and {} (0.45 of the sampling rate).",
            o.band_hz,
            0.45 / dt
        )));
    }
    // 1. Excitation.
    let kin = kinematics(&rec.theta, dt, 20.0);
    let w_max = kin.omega.iter().fold(0.0f64, |m, w| m.max(w.abs()));
    if w_max < o.min_speed {
        return Err(input(format!(
            "{src}: the shaft never turns faster than {w_max:.3} rad/s (below --min-speed {} rad/s): the trace has no excitation; run plateaus at constant speeds and an excitation current.",
            o.min_speed
        )));
    }
    let (imin, imax) = rec
        .current
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    if imax - imin <= 0.0 {
        return Err(input(format!(
            "{src}: the current `{}` is constant ({imin} A): the trace has no excitation to fit.",
            o.current_name
        )));
    }
    let mut warnings = Vec::new();
    let shift = o.timing.shift();
    // Usable for the response: fast enough, and not where the speed changes sign (a fast
    // reversal can jump over the minimum speed between two samples). The speed for that is
    // smoothed at 100 Hz only, so that a small oscillation about zero still shows its
    // reversals.
    let fast = kinematics(&rec.theta, dt, (100.0f64).min(0.4 / dt)).omega;
    let usable: Vec<bool> = (0..n)
        .map(|k| {
            let w = fast[k];
            w.abs() >= o.min_speed && (k == 0 || w.signum() == fast[k - 1].signum())
        })
        .collect();
    let speed = difference_speed(&rec.theta, dt);

    // 2. Frequency response.
    let stretch = excitation_stretch(&usable, dt);
    let nseg = choose_nseg(&stretch);
    let clean: Vec<bool> = widened(&o.gaps, RAW_GUARD).iter().map(|g| !g).collect();
    let (frf, frf_method) = measure(&rec.current, &speed, &stretch, &clean, dt, nseg, o.frf).ok_or_else(|| {
        input(format!(
            "{src}: --frf sine, but the current `{}` holds no stepped sine (three or more steps of one frequency each); use --frf h1.",
            o.current_name
        ))
    })?;

    // 3. Least squares, rigid.
    let ls_err = |e: TimeFitError| match e {
        TimeFitError::TooFewRows(k) => input(format!(
            "{src}: only {k} rows turn faster than --min-speed {} rad/s away from reversals and the ends; the trace has too little motion to fit (no excitation).",
            o.min_speed
        )),
        TimeFitError::NotExcited => input(format!(
            "{src}: the record does not excite the model: no acceleration to see J, or a single speed that cannot tell B from Coulomb friction; run plateaus at several speeds in both directions and an excitation current."
        )),
    };
    let cur = o.timing.align(&rec.current);
    let mut lso = TimeFitOptions {
        band_hz: o.band_hz,
        min_speed: o.min_speed,
        compliance: false,
        resamples: 400,
    };
    let ls_gaps = |band_hz: f64| widened(&o.gaps, edge_samples(band_hz, dt));
    let mut ls = least_squares::fit(&rec.theta, &cur, o.kt, dt, &ls_gaps(lso.band_hz), &lso)
        .map_err(ls_err)?;

    // No stretch without a reversal (e.g. a chirp about zero speed): the response is
    // measured over the whole record with the fitted Coulomb friction taken off the
    // current, which leaves the linear plant J s + B.
    let (frf, frf_method) = if frf.is_empty() && o.frf != FrfMethod::Sine {
        let tc = ls.coulomb.value / o.kt;
        let net: Vec<f64> = (0..n)
            .map(|k| rec.current[k] - tc * fast[k].signum())
            .collect();
        let all = vec![true; n];
        match measure(
            &net,
            &speed,
            &all,
            &clean,
            dt,
            choose_nseg(&all),
            FrfMethod::H1,
        ) {
            Some((pts, m)) if !pts.is_empty() => (
                pts,
                format!(
                    "{m}, over the whole record (speed reversals included) with the fitted Coulomb friction taken off the current"
                ),
            ),
            _ => (frf, frf_method),
        }
    } else {
        (frf, frf_method)
    };

    // 4. Flexible shaft.
    let mut two = None;
    let flex = two_mass::detect(
        &frf,
        ls.j.value,
        ls.b.value,
        o.kt,
        dt,
        shift,
        o.min_coherence,
    );
    if let Some((fa, fr)) = flex {
        // Below a quarter of the antiresonance, with the compliance term; the rigid fit
        // stays when that band is too narrow for the record.
        let low = TimeFitOptions {
            band_hz: o.band_hz.min(fa / 4.0),
            compliance: true,
            ..lso
        };
        match least_squares::fit(&rec.theta, &cur, o.kt, dt, &ls_gaps(low.band_hz), &low) {
            Ok(f) => {
                lso = low;
                ls = f;
            }
            Err(_) => warnings.push(format!(
                "the least squares below a quarter of the antiresonance ({:.1} Hz) found too few rows; the rigid fit over {} Hz is kept",
                fa / 4.0,
                lso.band_hz
            )),
        }
        two = two_mass::fit(
            &frf,
            o.kt,
            ls.b.value,
            dt,
            shift,
            ls.j.value,
            (fa, fr),
            0.5,
            2.0,
        );
        if two.is_none() {
            warnings.push(format!(
                "the response shows an antiresonance near {fa:.1} Hz and a resonance near {fr:.1} Hz, but the two-mass model could not be fitted; J is the least-squares value below {:.1} Hz",
                lso.band_hz
            ));
        }
    }

    // 5. Plateaus.
    let found = plateaus::find(
        &rec.theta,
        &rec.current,
        dt,
        o.min_speed,
        &widened(&o.gaps, RAW_GUARD),
    );
    let pfit = plateaus::fit(&found, o.kt, Some(ls.j.value));

    // 6. High-frequency asymptote (rigid only).
    let hf = if flex.is_none() {
        hf_inertia(&frf, o.kt, dt, shift, (10.0, 0.4 / dt), o.min_coherence)
    } else {
        None
    };

    // 7. The paper's route.
    let mut voltage_frf = Vec::new();
    let mut vroute = None;
    if let Some(v) = &rec.voltage {
        let gain = o.prior.as_ref().map_or(1.0, |p| p.voltage_gain);
        let u: Vec<f64> = v.iter().map(|x| x * gain).collect();
        match o.prior.as_ref().map(|p| p.motor) {
            Some(m) if m.l > 0.0 => {
                if let Some((pts, _)) =
                    measure(&u, &speed, &stretch, &clean, dt, nseg, FrfMethod::Auto)
                    && !pts.is_empty()
                {
                    voltage_frf = pts;
                    vroute = voltage_route::fit(
                        &voltage_frf,
                        &m,
                        dt,
                        CurrentTiming::Command.shift(),
                        o.min_coherence,
                    );
                }
                if vroute.is_none() {
                    warnings.push(
                        "the paper's route (voltage drive) could not fit a second-order response to the voltage column".into(),
                    );
                }
            }
            _ => warnings.push(
                "--voltage needs --rig with the motor's R, L > 0 and Ke for the paper's route; it was skipped".into(),
            ),
        }
    }

    // 8. Figures.
    let ls_method = format!(
        "time-domain least squares J·α + B·ω + T_c·sgn ω{} = Kt·i, 0–{} Hz, {} rows, block bootstrap",
        if ls.offset.is_some() { " + T₀" } else { "" },
        crate::plot::sig(ls.band_hz, 4),
        ls.rows
    );
    // The response supports the model where enough points are coherent: at least 5 and a
    // fifth of them (a chirp, say, is coherent at low frequency only, and that is enough).
    let band: Vec<f64> = frf
        .iter()
        .filter(|p| p.freq_hz >= 2.0 && p.freq_hz <= 0.4 / dt)
        .map(|p| p.coherence)
        .collect();
    let frf_coh = median(&band);
    let coherent = band.iter().filter(|&&c| c >= o.min_coherence).count();
    let frf_ok = coherent >= 5 && 5 * coherent >= band.len();
    let (j_total, j_method) = match &two {
        Some(t) => (
            t.j_total,
            format!(
                "two-mass fit of the frequency response ({} points)",
                t.points
            ),
        ),
        None => (ls.j, ls_method.clone()),
    };
    let (b_total, c_total, fr_method) = match &pfit {
        Some(p) => (
            p.b,
            p.coulomb,
            format!(
                "{} constant-speed plateaus, weighted line Kt·ī = B·ω̄ + T_c·sgn ω̄{}",
                found.len(),
                if p.offset.is_some() { " + T₀" } else { "" }
            ),
        ),
        None => {
            if found.len() < 3 {
                warnings.push(format!(
                    "{} constant-speed plateau(s) found, too few for friction: B and Coulomb come from the time-domain fit",
                    found.len()
                ));
            }
            (ls.b, ls.coulomb, ls_method.clone())
        }
    };
    if ls.offset.is_none() && pfit.as_ref().is_none_or(|p| p.offset.is_none()) {
        warnings.push(
            "the shaft turned one way only: a constant torque (e.g. a current-sensor offset) cannot be told from Coulomb friction".into(),
        );
    }
    let known = o.prior.as_ref().map(|p| p.known());
    let identified = match &o.prior {
        Some(p) => p.describe(),
        None => "the whole drivetrain (actuator + shaft + load); give --rig RIGFILE to subtract the actuator and get the load alone".into(),
    };
    // Load inertia: J₂ of the two-mass fit minus a load motor, or the total minus all known.
    let j_load = match (&two, &o.prior) {
        (Some(t), Some(p)) => t.j2.minus(p.load_motor.map_or(0.0, |m| m.j)),
        (_, _) => j_total.minus(known.map_or(0.0, |k| k.j)),
    };
    let j_load_method = match (&two, &o.prior) {
        (Some(_), Some(_)) => format!("{j_method}: J₂ (far side)"),
        (Some(_), None) => format!("{j_method}: J₁ + J₂"),
        (None, Some(_)) => format!("{j_method}, minus the rig file's actuator"),
        (None, None) => j_method.clone(),
    };
    let mut j = Figure::new(j_load, "kg·m²", j_load_method);
    let sub = |v: Value, f: fn(&super::prior::Part) -> f64| v.minus(known.as_ref().map_or(0.0, f));
    let mut b = Figure::new(
        sub(b_total, |k| k.b),
        "N·m·s/rad",
        if known.is_some() {
            format!("{fr_method}, minus the rig file's actuator")
        } else {
            fr_method.clone()
        },
    );
    let mut coulomb = Figure::new(
        sub(c_total, |k| k.coulomb),
        "N·m",
        if known.is_some() {
            format!("{fr_method}, minus the rig file's actuator")
        } else {
            fr_method.clone()
        },
    );

    // Checks.
    let rel_check = |f: &mut Figure, max: f64, total: f64, what: &str| {
        if !f.std.is_finite() {
            f.distrust(format!("{what} has no finite uncertainty"));
        } else if f.std > max * f.value.abs() && f.std > MAX_REL_OF_TOTAL * total.abs() {
            f.distrust(format!(
                "the uncertainty is {:.1} % of the value (more than {:.0} %)",
                100.0 * f.std / f.value.abs().max(1e-300),
                100.0 * max
            ));
        }
    };
    // J is the difference of two inertias when the actuator is subtracted: its own σ counts.
    if j.std > MAX_REL_J * j.value.abs() || !j.std.is_finite() {
        j.distrust(format!(
            "the uncertainty is {:.1} % of the value (more than {:.0} %)",
            100.0 * j.std / j.value.abs().max(1e-300),
            100.0 * MAX_REL_J
        ));
    }
    if j.value <= 0.0 {
        j.distrust("the inertia is not positive");
    }
    if ls.residual_ratio > MAX_RESIDUAL {
        let r = format!(
            "the time-domain fit leaves residuals of {:.0} % of the torque (more than {:.0} %): the model J·α + B·ω + T_c·sgn ω does not explain the current",
            100.0 * ls.residual_ratio,
            100.0 * MAX_RESIDUAL
        );
        j.distrust(r.clone());
        if pfit.is_none() {
            b.distrust(r.clone());
            coulomb.distrust(r);
        }
    }
    let low_coherence = format!(
        "the coherence of the frequency response is low ({coherent} of {} points reach {}, median {frf_coh:.2}): the current does not explain the motion",
        band.len(),
        o.min_coherence
    );
    if frf.is_empty() {
        warnings.push(
            "no frequency response could be measured (no stretch without a speed reversal): J rests on the time-domain fit alone; add an excitation at a constant mean speed".into(),
        );
    } else if !frf_ok {
        // Low coherence counts against J when the response backs it (two-mass fit) or was
        // measured on a designed excitation (multisine, stepped sine, or bins of which at
        // least 5 are coherent); over a stretch without excitation it only says that no
        // cross-check could be made.
        let designed = !frf_method.starts_with("H1 with coherence, ")
            || frf.iter().filter(|p| p.coherence >= 0.5).count() >= 5;
        if two.is_some() || designed {
            j.distrust(low_coherence.clone());
        } else {
            warnings.push(format!("{low_coherence}; J rests on the time-domain fit"));
        }
    }
    if let Some(a) = &hf
        && !ls.j.agrees(&a.j, 3.0, 0.03)
    {
        j.distrust(format!(
            "the least-squares J ({:.4e}) and the high-frequency asymptote ({:.4e} ± {:.1e}) disagree",
            ls.j.value, a.j.value, a.j.std
        ));
    }
    if let Some(t) = &two {
        if !t.j_total.agrees(&ls.j, 3.0, 0.03) {
            j.distrust(format!(
                "the two-mass total inertia ({:.4e}) and the low-band least-squares one ({:.4e}) disagree",
                t.j_total.value, ls.j.value
            ));
        }
        if let Some(p) = &o.prior
            && !t.j1.agrees(&Value::new(p.actuator.j, 0.0), 3.0, 0.05)
        {
            warnings.push(format!(
                "the two-mass fit puts {:.4e} kg·m² on the actuator side, the rig file's actuator has {:.4e}",
                t.j1.value, p.actuator.j
            ));
        }
    }
    let total = Totals {
        j: j_total,
        b: b_total,
        coulomb: c_total,
    };
    rel_check(&mut b, MAX_REL, total.b.value, "B");
    rel_check(
        &mut coulomb,
        MAX_REL,
        total.coulomb.value,
        "Coulomb friction",
    );
    if let Some(p) = &pfit
        && p.chi2_red > MAX_CHI2
    {
        let r = format!(
            "the plateau currents do not lie on B·ω + T_c·sgn ω (χ²/dof = {:.0}): the friction is not of that form (e.g. a fan's ω²)",
            p.chi2_red
        );
        b.distrust(r.clone());
        coulomb.distrust(r);
    }
    for (f, name) in [(&mut b, "B"), (&mut coulomb, "Coulomb friction")] {
        if f.value < -2.0 * f.std {
            f.distrust(format!("{name} is negative beyond its uncertainty"));
        }
    }
    let (ks, shaft_damping) = match &two {
        Some(t) => {
            let mut k = Figure::new(
                t.ks,
                "N·m/rad",
                format!(
                    "two-mass fit: antiresonance {:.2} Hz, resonance {:.2} Hz",
                    t.f_anti_hz, t.f_res_hz
                ),
            );
            rel_check(&mut k, MAX_REL_J, t.ks.value, "K_s");
            if t.chi2_red > MAX_CHI2 {
                k.distrust(format!(
                    "the two-mass model does not fit the response (χ²/dof = {:.0})",
                    t.chi2_red
                ));
                j.distrust("the two-mass model behind J does not fit the response");
            }
            if t.median_coherence < o.min_coherence {
                k.distrust(format!(
                    "the coherence of the points fitted is low (median {:.2})",
                    t.median_coherence
                ));
            }
            let c = Figure::new(t.damping, "N·m·s/rad", "two-mass fit".to_string());
            (Some(k), Some(c))
        }
        None => (None, None),
    };
    if let Some(v) = &vroute
        && !v.j.agrees(&j_total, 3.0, 0.05)
    {
        warnings.push(format!(
            "the paper's route gives J = {:.4e} ± {:.1e} for the whole drivetrain, the current-drive methods {:.4e}",
            v.j.value, v.j.std, j_total.value
        ));
    }
    let mut method = format!("J: {}; B, Coulomb: {}", j.method, b.method);
    if let Some(k) = &ks {
        method += &format!("; K_s: {}", k.method);
    }
    let reliable =
        j.reliable && b.reliable && coulomb.reliable && ks.as_ref().is_none_or(|k| k.reliable);
    Ok(Identification {
        source: Source {
            trace: src.clone(),
            rows: n,
            rate_hz: 1.0 / dt,
            duration_s: n as f64 * dt,
            angle: rec.angle_note.clone(),
            current: format!("{} ({})", o.current_name, o.timing.name()),
            kt: o.kt,
        },
        identified,
        j,
        b,
        coulomb,
        ks,
        shaft_damping,
        method,
        reliable,
        warnings,
        total,
        estimates: Estimates {
            frf_method,
            least_squares: Some(ls),
            plateaus: found,
            plateau_fit: pfit,
            hf_asymptote: hf,
            two_mass: two,
            voltage_route: vroute,
        },
        frf,
        voltage_frf,
    })
}

/// The model drawn over the measured response: rigid `(J, B)` or the two-mass fit.
pub fn model_response(
    id: &Identification,
    f_hz: f64,
    dt: f64,
    shift: f64,
) -> rustfft::num_complex::Complex<f64> {
    let kt = id.source.kt;
    match &id.estimates.two_mass {
        Some(t) => two_mass::TwoMassModel {
            j1: t.j1.value,
            j2: t.j2.value,
            ks: t.ks.value,
            c: t.damping.value,
            b: id.total.b.value,
            tau: t.lag.value,
        }
        .response(kt, f_hz, dt, shift),
        None => super::asymptote::rigid_response(
            id.total.j.value,
            id.total.b.value,
            kt,
            0.0,
            f_hz,
            dt,
            shift,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::widened;

    #[test]
    fn gaps_are_widened_and_none_is_empty() {
        let g = [false, true, false, false, false, false, true];
        let w = widened(&g, 1);
        assert_eq!(w, [true, true, true, false, false, true, true]);
        assert!(widened(&[false; 5], 3).is_empty());
        assert!(widened(&[], 3).is_empty());
    }
}
