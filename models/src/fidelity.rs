//! Fidelity of an emulated load against the real one: speed error, impedance error over
//! frequency, passivity margin. Pure functions of trace columns (SI units).

use crate::tf::Complex;
use nalgebra::{DMatrix, DVector};
use std::f64::consts::PI;

/// Error of an emulated run's speed against the real-load run's, in the signal's unit and
/// in % of the real run's range (max − min), as `hil compare` states it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedError {
    /// Range of the reference, rad/s.
    pub range: f64,
    /// RMS of emulated − reference, rad/s.
    pub rms: f64,
    /// Largest |emulated − reference|, rad/s.
    pub max: f64,
    /// RMS error in % of the range.
    pub rms_pct: f64,
    /// Max error in % of the range.
    pub max_pct: f64,
}

/// Compares `emulated` with `reference` sample by sample (the shorter length; non-finite
/// samples of `emulated` count as an infinite error).
pub fn speed_error(reference: &[f64], emulated: &[f64]) -> SpeedError {
    let n = reference.len().min(emulated.len());
    let (lo, hi) = reference[..n]
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let range = hi - lo;
    let (mut sq, mut max) = (0.0, 0.0f64);
    for k in 0..n {
        let e = emulated[k] - reference[k];
        let e = if e.is_finite() { e } else { f64::INFINITY };
        sq += e * e;
        max = max.max(e.abs());
    }
    let rms = (sq / n.max(1) as f64).sqrt();
    SpeedError {
        range,
        rms,
        max,
        rms_pct: 100.0 * rms / range,
        max_pct: 100.0 * max / range,
    }
}

/// [`speed_error`] over the samples whose time `t` (s) lies in [t0, t1) only, the range
/// being that window's.
pub fn speed_error_window(
    t: &[f64],
    reference: &[f64],
    emulated: &[f64],
    t0: f64,
    t1: f64,
) -> SpeedError {
    let pick = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .zip(t)
            .filter(|(_, t)| (t0..t1).contains(*t))
            .map(|(x, _)| *x)
            .collect()
    };
    speed_error(&pick(reference), &pick(emulated))
}

/// Complex amplitudes `C_k` (so that `y ≈ Re(C_k e^{jω_k t})`) of the lines `freqs_hz` (Hz)
/// in each of `signals` sampled at times `t` (s), from one least-squares fit of all lines
/// plus an offset and a linear drift: exact for steady sinusoids whatever the record
/// length. NaN amplitudes when the fit is singular (too few samples or repeated lines).
pub fn line_amplitudes(t: &[f64], signals: &[&[f64]], freqs_hz: &[f64]) -> Vec<Vec<Complex>> {
    let n = t.len();
    let p = 2 + 2 * freqs_hz.len();
    let nan = vec![vec![Complex::new(f64::NAN, f64::NAN); freqs_hz.len()]; signals.len()];
    if n < p {
        return nan;
    }
    let (t0, t1) = (t[0], t[n - 1]);
    let (mid, half) = (0.5 * (t0 + t1), (0.5 * (t1 - t0)).max(f64::MIN_POSITIVE));
    let w: Vec<f64> = freqs_hz.iter().map(|f| 2.0 * PI * f).collect();
    let mut gram = DMatrix::<f64>::zeros(p, p);
    let mut rhs = DMatrix::<f64>::zeros(p, signals.len());
    let mut basis = DVector::<f64>::zeros(p);
    for i in 0..n {
        let tt = t[i] - t0;
        basis[0] = 1.0;
        basis[1] = (t[i] - mid) / half;
        for (k, wk) in w.iter().enumerate() {
            let (s, c) = (wk * tt).sin_cos();
            basis[2 + 2 * k] = c;
            basis[3 + 2 * k] = s;
        }
        gram.ger(1.0, &basis, &basis, 1.0);
        for (c, y) in signals.iter().enumerate() {
            for r in 0..p {
                rhs[(r, c)] += basis[r] * y[i];
            }
        }
    }
    let Some(chol) = gram.cholesky() else {
        return nan;
    };
    let x = chol.solve(&rhs);
    (0..signals.len())
        .map(|c| {
            (0..freqs_hz.len())
                .map(|k| {
                    // a cos(ω(t − t0)) + b sin(ω(t − t0)) = Re((a − jb) e^{jω(t − t0)}),
                    // referred to t = 0.
                    Complex::new(x[(2 + 2 * k, c)], -x[(3 + 2 * k, c)])
                        * Complex::from_polar(1.0, -w[k] * t0)
                })
                .collect()
        })
        .collect()
}

/// The impedance an emulated load presents at one frequency.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImpedancePoint {
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// Z(jω), N·m·s/rad: real part the damping, imaginary part J·ω for an inertia.
    pub z: Complex,
}

/// `Z(jω) = T₁/Ω − (J₁·jω + B₁)` at each of `freqs_hz` (Hz) from samples of time `t` (s),
/// actuator torque `torque` (N·m) and shaft speed `speed` (rad/s) of a multisine run; `j1`
/// (kg·m²) and `b1` (N·m·s/rad) are the actuator's own rotor. Pass the settled part only.
///
/// `torque_delay` (s): how much the torque samples lag the speed samples. A current
/// sampled at t_k under a command held over each cycle is the torque of [t_{k−1}, t_k)
/// (centre t_k − T/2) while the speed is that of t_k; a current loop of time constant τ
/// moves that centre τ later: pass T/2 − τ (0.42 ms at 1 kHz with the PA228's 2 kHz loop).
/// Uncorrected (0), the skew reads as a phase error ≈ `−ω(T/2 − τ)·(J₁ + J_L)/J_L` of the
/// load's impedance: −17° at 50 Hz for the paper's rotor, on the real load itself.
pub fn impedance(
    t: &[f64],
    torque: &[f64],
    speed: &[f64],
    freqs_hz: &[f64],
    j1: f64,
    b1: f64,
    torque_delay: f64,
) -> Vec<ImpedancePoint> {
    let amps = line_amplitudes(t, &[torque, speed], freqs_hz);
    freqs_hz
        .iter()
        .enumerate()
        .map(|(k, &f)| {
            let w = 2.0 * PI * f;
            let tq = amps[0][k] * Complex::from_polar(1.0, w * torque_delay);
            ImpedancePoint {
                freq_hz: f,
                z: tq / amps[1][k] - Complex::new(b1, j1 * w),
            }
        })
        .collect()
}

/// How one measured impedance point compares with its target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImpedanceError {
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// 100·(|Z| − |Z_target|)/|Z_target|, %.
    pub magnitude_pct: f64,
    /// ∠Z − ∠Z_target wrapped to (−180°, 180°], degrees.
    pub phase_deg: f64,
    /// Both within the limits.
    pub within: bool,
}

/// Impedance errors over frequency against a target and the bandwidth they give.
#[derive(Debug, Clone, PartialEq)]
pub struct ImpedanceFidelity {
    /// Per point, by increasing frequency.
    pub points: Vec<ImpedanceError>,
    /// Highest frequency below the first point outside the limits (the top point when all
    /// are within, 0 when the lowest fails), Hz.
    pub bandwidth_hz: f64,
}

/// Errors of `points` against `target(f)` (the load's impedance at f Hz, N·m·s/rad, e.g.
/// `B_L + jω·J_L`), with limits `max_mag_pct` (%) and `max_phase_deg` (degrees).
pub fn impedance_fidelity(
    points: &[ImpedancePoint],
    target: impl Fn(f64) -> Complex,
    max_mag_pct: f64,
    max_phase_deg: f64,
) -> ImpedanceFidelity {
    let mut sorted = points.to_vec();
    sorted.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
    let mut out = Vec::with_capacity(sorted.len());
    let (mut bandwidth, mut failed) = (0.0, false);
    for p in &sorted {
        let zt = target(p.freq_hz);
        let magnitude_pct = 100.0 * (p.z.norm() - zt.norm()) / zt.norm();
        let mut d = (p.z.arg() - zt.arg()).to_degrees();
        while d > 180.0 {
            d -= 360.0;
        }
        while d <= -180.0 {
            d += 360.0;
        }
        let within = magnitude_pct.abs() <= max_mag_pct && d.abs() <= max_phase_deg;
        if !failed {
            if within {
                bandwidth = p.freq_hz;
            } else {
                failed = true;
            }
        }
        out.push(ImpedanceError {
            freq_hz: p.freq_hz,
            magnitude_pct,
            phase_deg: d,
            within,
        });
    }
    ImpedanceFidelity {
        points: out,
        bandwidth_hz: bandwidth,
    }
}

/// What the actuator's side of the shaft is, for the energy balance of [`passivity`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorSide {
    /// Rotor inertia J₁, kg·m².
    pub j: f64,
    /// Viscous friction B₁, N·m·s/rad.
    pub b: f64,
    /// Coulomb friction T_c1, N·m.
    pub coulomb: f64,
}

/// One stretch of time over which the emulated load gave back energy a passive load with
/// the target's inertia could not have.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveEpisode {
    /// Start, s: where the load's dissipated energy peaked.
    pub t_start: f64,
    /// End, s: where it bottomed out.
    pub t_end: f64,
    /// Energy generated, J (the drop of the dissipated energy).
    pub energy: f64,
}

/// Energy balance of the far side of the shaft over a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Passivity {
    /// Energy the far side absorbed from the shaft, ∫T_s·ω dt, J (last sample).
    pub absorbed: f64,
    /// Energy it dissipated, absorbed − ½J_L(ω² − ω₀²), J (last sample); a real passive load
    /// never lets this decrease.
    pub dissipated: f64,
    /// The least energy the far side had absorbed at any time, J: below 0 it had given back
    /// more than it ever took (active in the strict sense, whatever its inertia).
    pub min_absorbed: f64,
    /// Energy throughput ∫|T₁·ω| dt of the actuator, J: the scale to judge the others by.
    pub throughput: f64,
    /// The largest drop of the dissipated energy, J (0 for a passive load): energy the
    /// emulator put into the rig that the real load could not have.
    pub active_energy: f64,
    /// Passivity margin: −active_energy/throughput (0 = just passive, < 0 active).
    pub margin: f64,
    /// Every drop of the dissipated energy larger than the bound asked for, in time order.
    pub episodes: Vec<ActiveEpisode>,
}

/// The energy the emulated far side exchanged with the actuator, from trace columns: time
/// `t` (s), actuator torque `torque` (Kt₁·i₁, N·m; sample k is the torque held over
/// [t_{k−1}, t_k), as a current sampled at the end of its cycle) and shaft speed `speed`
/// (rad/s), the actuator's own rotor `actuator`, and the target load's inertia `jl`
/// (kg·m²). The shaft torque on the far side is `T₁ − J₁·dω/dt − B₁ω − T_c1·sgn ω`; its
/// work is summed cycle by cycle against the cycle's mean speed (the J₁ term exactly, as
/// ½J₁Δω²), so nothing is differentiated.
/// Episodes: drops of the dissipated energy by more than `bound` (J).
pub fn passivity(
    t: &[f64],
    torque: &[f64],
    speed: &[f64],
    actuator: &ActuatorSide,
    jl: f64,
    bound: f64,
) -> Passivity {
    let n = t.len().min(torque.len()).min(speed.len());
    let mut absorbed = 0.0;
    let mut throughput = 0.0;
    let w0 = speed.first().copied().unwrap_or(0.0);
    let mut peak = (0.0f64, t.first().copied().unwrap_or(0.0));
    let mut trough = peak;
    let mut episodes = Vec::new();
    let mut active = 0.0f64;
    let mut dissipated = 0.0;
    let mut min_absorbed = 0.0f64;
    let close = |peak: (f64, f64), trough: (f64, f64), episodes: &mut Vec<ActiveEpisode>| {
        if peak.0 - trough.0 > bound {
            episodes.push(ActiveEpisode {
                t_start: peak.1,
                t_end: trough.1,
                energy: peak.0 - trough.0,
            });
        }
    };
    for k in 1..n {
        let h = t[k] - t[k - 1];
        let (wa, wb) = (speed[k - 1], speed[k]);
        // The torque sample k is the torque held over [t_{k−1}, t_k) (a current sampled at
        // the end of its cycle): its work is T_k times the mean speed of that cycle.
        let p1 = torque[k] * 0.5 * (wa + wb);
        let fric = |w: f64| actuator.b * w * w + actuator.coulomb * w.abs();
        let own = 0.5 * (fric(wa) + fric(wb));
        absorbed += h * (p1 - own) - 0.5 * actuator.j * (wb * wb - wa * wa);
        min_absorbed = min_absorbed.min(absorbed);
        throughput += h * p1.abs();
        dissipated = absorbed - 0.5 * jl * (wb * wb - w0 * w0);
        if dissipated > peak.0 {
            close(peak, trough, &mut episodes);
            peak = (dissipated, t[k]);
            trough = peak;
        } else if dissipated < trough.0 {
            trough = (dissipated, t[k]);
            active = active.max(peak.0 - trough.0);
        }
    }
    close(peak, trough, &mut episodes);
    Passivity {
        absorbed,
        dissipated,
        min_absorbed,
        throughput,
        active_energy: active,
        margin: if throughput > 0.0 {
            -active / throughput
        } else {
            0.0
        },
        episodes,
    }
}

/// The columns of one run a fidelity report needs (one entry per cycle).
#[derive(Debug, Clone, Copy)]
pub struct RunColumns<'a> {
    /// Time, s.
    pub t: &'a [f64],
    /// Actuator torque Kt₁·i₁ (`td_tq`), N·m.
    pub torque: &'a [f64],
    /// Actuator speed (`Vdmf`), rad/s.
    pub speed: &'a [f64],
}

/// What `hil compare` reports of an emulated run against the real-load run, besides the
/// impedance (which needs a multisine run: [`impedance`], [`impedance_fidelity`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FidelityReport {
    /// Vdmf error over the whole record.
    pub speed: SpeedError,
    /// Energy balance of the emulated far side.
    pub emulated: Passivity,
    /// The same of the real load's run (its active energy is what the method reads on a
    /// passive load: friction and noise not modelled).
    pub real: Passivity,
    /// One sentence per stretch where the emulation gave back more energy than `bound`
    /// beyond what the real run shows anywhere.
    pub warnings: Vec<String>,
}

/// The fidelity report of `emulated` against `real`: speed error, passivity of both (the
/// actuator's own rotor `actuator`, the target load's inertia `jl`), and a warning for each
/// active stretch of the emulated run that gave back more than `bound_fraction` of the
/// actuator's energy throughput plus the largest active energy the real run itself shows.
pub fn report(
    real: &RunColumns,
    emulated: &RunColumns,
    actuator: &ActuatorSide,
    jl: f64,
    bound_fraction: f64,
) -> FidelityReport {
    let speed = speed_error(real.speed, emulated.speed);
    let real_p = passivity(real.t, real.torque, real.speed, actuator, jl, f64::INFINITY);
    let probe = passivity(
        emulated.t,
        emulated.torque,
        emulated.speed,
        actuator,
        jl,
        f64::INFINITY,
    );
    let bound = bound_fraction * probe.throughput + real_p.active_energy;
    let emulated_p = passivity(
        emulated.t,
        emulated.torque,
        emulated.speed,
        actuator,
        jl,
        bound,
    );
    let warnings = emulated_p
        .episodes
        .iter()
        .map(|e| {
            format!(
                "the emulated load was active from {:.3} s to {:.3} s: it gave back {:.3e} J that a passive load of J_L = {jl:e} kg·m² could not ({:.2} % of the actuator's throughput; the real run's worst is {:.3e} J)",
                e.t_start,
                e.t_end,
                e.energy,
                100.0 * e.energy / emulated_p.throughput.max(f64::MIN_POSITIVE),
                real_p.active_energy
            )
        })
        .collect();
    FidelityReport {
        speed,
        emulated: emulated_p,
        real: real_p,
        warnings,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Samples of a rigid shaft J ω' = T − Bω under a torque held over each cycle (exact
    /// ZOH), with the torque sampled at the end of its cycle as a current sensor does.
    fn rigid_run(
        j: f64,
        b: f64,
        torque: impl Fn(f64) -> f64,
        n: usize,
        dt: f64,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let (mut t, mut tq, mut w) = (Vec::new(), Vec::new(), Vec::new());
        let (mut omega, mut last) = (0.0f64, 0.0f64);
        let e = (-b / j * dt).exp();
        for k in 0..n {
            let tk = k as f64 * dt;
            t.push(tk);
            tq.push(last); // the torque of the cycle that has just ended
            w.push(omega);
            let u = torque(tk);
            omega = u / b + (omega - u / b) * e;
            last = u;
        }
        (t, tq, w)
    }

    #[test]
    fn line_amplitudes_are_exact_for_sines_with_offset_and_drift() {
        let dt = 1e-3;
        let t: Vec<f64> = (0..3000).map(|k| 0.25 + k as f64 * dt).collect();
        let y: Vec<f64> = t
            .iter()
            .map(|&t| {
                3.0 + 0.5 * t
                    + 2.0 * (2.0 * PI * 7.0 * t + 0.3).cos()
                    + 0.7 * (2.0 * PI * 41.0 * t - 1.1).cos()
            })
            .collect();
        let c = &line_amplitudes(&t, &[&y], &[7.0, 41.0])[0];
        assert!(
            (c[0] - Complex::from_polar(2.0, 0.3)).norm() < 1e-9,
            "{:?}",
            c[0]
        );
        assert!(
            (c[1] - Complex::from_polar(0.7, -1.1)).norm() < 1e-9,
            "{:?}",
            c[1]
        );
    }

    /// A real rigid inertia measured from sampled current and speed: with the half-cycle
    /// skew corrected the impedance beyond J₁ is J_L·jω + B_L within 2 % and 1.5° to 50 Hz
    /// (what is left is the ZOH's sinc and the viscous part); uncorrected, the phase error
    /// is the closed form −ωT/2·(J₁ + J_L)/J_L within 15 %.
    #[test]
    fn impedance_of_a_real_inertia_with_and_without_the_sampling_skew() {
        let (j1, jl, b) = (3.2e-6, 2e-6, 3.3e-6);
        let dt = 1e-3;
        let freqs = [5.0, 20.0, 50.0];
        let torque = |t: f64| {
            0.01 + freqs
                .iter()
                .map(|f| 2e-3 * (2.0 * PI * f * t).sin())
                .sum::<f64>()
        };
        let (t, tq, w) = rigid_run(j1 + jl, b, torque, 20000, dt);
        let s = 10000; // after 6 time constants J/B
        let target = |f: f64| Complex::new(b - 2.3e-6, jl * 2.0 * PI * f);
        let fixed = impedance(&t[s..], &tq[s..], &w[s..], &freqs, j1, 2.3e-6, 0.5 * dt);
        let fid = impedance_fidelity(&fixed, target, 2.0, 1.5);
        assert_eq!(fid.bandwidth_hz, 50.0, "{fid:?}");
        let raw = impedance(&t[s..], &tq[s..], &w[s..], &freqs, j1, 2.3e-6, 0.0);
        let fid = impedance_fidelity(&raw, target, 100.0, 180.0);
        for p in &fid.points {
            let expect = -(PI * p.freq_hz * dt * (j1 + jl) / jl).to_degrees();
            assert!(
                (p.phase_deg - expect).abs() < 0.15 * expect.abs(),
                "{} Hz: {} vs {expect}",
                p.freq_hz,
                p.phase_deg
            );
        }
    }

    /// Passive load: no active energy, and the dissipated energy is ∫B_L ω² dt. A load
    /// with negative damping −B_a gives back ∫B_a ω² over the stretch it is active.
    #[test]
    fn passivity_of_passive_and_active_loads() {
        let (j1, b1) = (3.2e-6, 2.3e-6);
        let dt = 1e-4;
        let act = ActuatorSide {
            j: j1,
            b: b1,
            coulomb: 0.0,
        };
        let drive = |t: f64| 5e-3 * (2.0 * PI * 3.0 * t).sin();
        for (jl, bl) in [(2e-6, 1e-6), (2e-6, -1e-6)] {
            // Rigid shaft, actuator + load: (J₁+J_L)ω' = T − (B₁ + B_L)ω, fine steps.
            let (t, tq, w) = rigid_run(j1 + jl, b1 + bl, drive, 20000, dt);
            let p = passivity(&t, &tq, &w, &act, jl, 1e-9);
            let expect: f64 = (1..w.len())
                .map(|k| 0.5 * dt * bl * (w[k] * w[k] + w[k - 1] * w[k - 1]))
                .sum();
            assert!(
                (p.dissipated - expect).abs() < 0.02 * expect.abs(),
                "B_L {bl}: {} vs {expect}",
                p.dissipated
            );
            if bl > 0.0 {
                assert!(p.active_energy < 1e-3 * p.throughput, "{p:?}");
                assert!(p.margin > -1e-3);
            } else {
                assert!(
                    (p.active_energy + expect).abs() < 0.02 * expect.abs(),
                    "{p:?}"
                );
                assert!(p.margin < -0.01, "{p:?}");
                assert!(!p.episodes.is_empty());
            }
        }
    }
}
