//! Worst-case search over what the emulator believes of the rig: the load model's copy of
//! the motor parameters (J, B, Kt, Coulomb of both motors, the shaft stiffness) is off by
//! relative errors within a box, the simulated rig integrating the true values. A
//! [`Pair`] holds a real-load run (computed once) and the emulated rig; [`Pair::evaluate`]
//! runs the emulated side in-process ([`super::harness`]) with a perturbed
//! [`EmulatorRig`] and returns the speed error.

use super::harness::run_lockstep;
use super::{Emulator, EmulatorRig, LawSpec};
use crate::fidelity::{SpeedError, speed_error};
use crate::load::LoadSpec;
use crate::motor::MotorParams;
use crate::params::ParamError;
use crate::random::hash_uniform;
use crate::rig::RigParams;
use crate::signal::SignalSpec;
use std::path::{Path, PathBuf};

/// Relative errors of the emulator's copy of the rig (0.1 = the emulator believes 10 %
/// more than the truth). Index order: [`Perturbation::NAMES`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Perturbation(pub [f64; 9]);

impl Perturbation {
    /// Names of the nine errors, in index order.
    pub const NAMES: [&'static str; 9] = ["J1", "B1", "Kt1", "Tc1", "J2", "B2", "Kt2", "Tc2", "Ks"];

    /// The nominal case (no error).
    pub fn none() -> Self {
        Perturbation([0.0; 9])
    }

    /// The issue's box: ±10 % on J, B, Kt and K_s, ±20 % on Coulomb friction.
    pub fn issue_box() -> Self {
        Perturbation([0.1, 0.1, 0.1, 0.2, 0.1, 0.1, 0.1, 0.2, 0.1])
    }

    fn motor(m: &MotorParams, e: &[f64]) -> MotorParams {
        let mut m = m.clone();
        m.j *= 1.0 + e[0];
        m.b *= 1.0 + e[1];
        m.kt *= 1.0 + e[2];
        m.ke *= 1.0 + e[2];
        m.coulomb *= 1.0 + e[3];
        m
    }

    /// The emulator's perturbed copy of `rig`.
    pub fn apply(&self, rig: &EmulatorRig) -> EmulatorRig {
        let mut r = rig.clone();
        r.actuator = Self::motor(&rig.actuator, &self.0[0..4]);
        r.motor = Self::motor(&rig.motor, &self.0[4..8]);
        r.shaft_stiffness = rig.shaft_stiffness.map(|k| k * (1.0 + self.0[8]));
        r
    }

    /// A rig file's perturbed copy (what a load model reads from its own `rig:` file): the
    /// motors as [`Perturbation::apply`], the shaft's stiffness scaled (its shear modulus, or
    /// `ks` of a flexible coupling).
    pub fn apply_to_rig_file(&self, rig: &RigParams) -> RigParams {
        use crate::coupling::CouplingParams as C;
        let mut r = rig.clone();
        r.actuator = Self::motor(&rig.actuator, &self.0[0..4]);
        r.load_motor = rig
            .load_motor
            .as_ref()
            .map(|m| Self::motor(m, &self.0[4..8]));
        let s = 1.0 + self.0[8];
        r.coupling = match rig.coupling.clone() {
            C::Rigid => C::Rigid,
            C::Flexible { ks, damping } => C::Flexible {
                ks: ks * s,
                damping,
            },
            C::Shaft {
                g,
                d,
                length,
                damping,
            } => C::Shaft {
                g: g * s,
                d,
                length,
                damping,
            },
        };
        r
    }

    /// The corners of the box `bound` (each error at ±its bound; errors whose bound is 0
    /// stay 0): 2^(number of non-zero bounds) points.
    pub fn corners(bound: &Perturbation) -> Vec<Perturbation> {
        let dims: Vec<usize> = (0..9).filter(|&i| bound.0[i] != 0.0).collect();
        (0..1u32 << dims.len())
            .map(|m| {
                let mut p = [0.0; 9];
                for (b, &i) in dims.iter().enumerate() {
                    p[i] = if m >> b & 1 == 1 {
                        bound.0[i]
                    } else {
                        -bound.0[i]
                    };
                }
                Perturbation(p)
            })
            .collect()
    }

    /// Errors common to both motors and differences between them: for each of J, B, Kt,
    /// Coulomb (in that order) the actuator's error is `common + diff`, the load motor's
    /// `common − diff`; the shaft's `ks`.
    pub fn common_differential(common: [f64; 4], diff: [f64; 4], ks: f64) -> Perturbation {
        let mut p = [0.0; 9];
        for i in 0..4 {
            p[i] = common[i] + diff[i];
            p[4 + i] = common[i] - diff[i];
        }
        p[8] = ks;
        Perturbation(p)
    }

    /// The corners of a common-mode box × a differential box (see
    /// [`Perturbation::common_differential`]; bounds of 0 stay 0).
    pub fn common_differential_corners(common: [f64; 4], diff: [f64; 4]) -> Vec<Perturbation> {
        let mut b = [0.0; 9];
        b[..4].copy_from_slice(&common);
        b[4..8].copy_from_slice(&diff);
        Self::corners(&Perturbation(b))
            .into_iter()
            .map(|c| {
                let mut cm = [0.0; 4];
                let mut df = [0.0; 4];
                cm.copy_from_slice(&c.0[..4]);
                df.copy_from_slice(&c.0[4..8]);
                Self::common_differential(cm, df, 0.0)
            })
            .collect()
    }

    /// `n` points drawn uniformly in the box `bound`, deterministic in `seed`.
    pub fn random(bound: &Perturbation, n: usize, seed: u64) -> Vec<Perturbation> {
        (0..n)
            .map(|k| {
                let mut p = [0.0; 9];
                for (i, v) in p.iter_mut().enumerate() {
                    let u = hash_uniform(seed, (k * 9 + i) as u64);
                    *v = (2.0 * u - 1.0) * bound.0[i];
                }
                Perturbation(p)
            })
            .collect()
    }
}

impl std::fmt::Display for Perturbation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = Self::NAMES
            .iter()
            .zip(self.0)
            .map(|(n, v)| format!("{n} {:+.0} %", 100.0 * v))
            .collect();
        write!(f, "{}", parts.join(", "))
    }
}

/// A real-load / emulated-load pair under one stimulus.
pub struct Pair {
    /// Directory the rig files' relative paths are resolved against.
    pub base_dir: PathBuf,
    /// The emulated rig (true parameters: actuator, shaft, load motor, no load).
    pub emulated: RigParams,
    /// The load the emulator emulates.
    pub load: LoadSpec,
    /// The stimulus td.
    pub td: SignalSpec,
    /// Number of cycles.
    pub cycles: usize,
    /// Cycle period, s.
    pub dt: f64,
    /// ω₁ of the real-load run, rad/s, one per cycle.
    pub real_speed: Vec<f64>,
    /// The whole real-load run.
    pub real: super::harness::Recording,
}

/// A judged emulated run.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The perturbation of the emulator's copy.
    pub perturbation: Perturbation,
    /// ω₁ error against the real-load run over the whole record.
    pub error: SpeedError,
}

impl Pair {
    /// Builds the pair: runs the real-load rig `real` once under `td` for `cycles` cycles.
    pub fn new(
        base_dir: &Path,
        real: &RigParams,
        emulated: &RigParams,
        load: &LoadSpec,
        td: &SignalSpec,
        cycles: usize,
        dt: f64,
    ) -> Result<Pair, ParamError> {
        let mut sig = td.build(base_dir)?;
        let r = run_lockstep(real, base_dir, &mut sig, None, cycles, dt)?;
        Ok(Pair {
            base_dir: base_dir.to_path_buf(),
            emulated: emulated.clone(),
            load: load.clone(),
            td: td.clone(),
            cycles,
            dt,
            real_speed: r.vdmf.clone(),
            real: r,
        })
    }

    /// The emulator's exact copy of the emulated rig.
    pub fn nominal_knowledge(&self) -> EmulatorRig {
        EmulatorRig::from_rig(&self.emulated, self.dt).expect("the emulated rig has a load motor")
    }

    /// Runs the emulated side with `law` and the emulator's copy of the rig off by `p`;
    /// returns the whole recording.
    pub fn run(
        &self,
        law: &LawSpec,
        p: &Perturbation,
    ) -> Result<super::harness::Recording, ParamError> {
        self.run_known(law, &p.apply(&self.nominal_knowledge()))
    }

    /// Runs the emulated side with `law` and the emulator's copy of the rig `known` (e.g.
    /// read from a calibrated rig file); returns the whole recording.
    pub fn run_known(
        &self,
        law: &LawSpec,
        known: &EmulatorRig,
    ) -> Result<super::harness::Recording, ParamError> {
        let mut emu = Emulator::new(law, self.load.build(&self.base_dir)?, known.clone());
        let mut sig = self.td.build(&self.base_dir)?;
        run_lockstep(
            &self.emulated,
            &self.base_dir,
            &mut sig,
            Some(&mut emu),
            self.cycles,
            self.dt,
        )
    }

    /// The speed error of `law` with the emulator's copy of the rig `known`.
    pub fn evaluate_known(
        &self,
        law: &LawSpec,
        known: &EmulatorRig,
    ) -> Result<SpeedError, ParamError> {
        let r = self.run_known(law, known)?;
        Ok(speed_error(&self.real_speed, &r.vdmf))
    }

    /// The speed error of `law` with the emulator's copy off by `p`.
    pub fn evaluate(&self, law: &LawSpec, p: &Perturbation) -> Result<Outcome, ParamError> {
        let r = self.run(law, p)?;
        Ok(Outcome {
            perturbation: *p,
            error: speed_error(&self.real_speed, &r.vdmf),
        })
    }

    /// Evaluates every perturbation of `ps` (on two threads); outcomes in the same order.
    pub fn evaluate_all(
        &self,
        law: &LawSpec,
        ps: &[Perturbation],
    ) -> Result<Vec<Outcome>, ParamError> {
        let half = ps.len().div_ceil(2);
        let (a, b) = ps.split_at(half.min(ps.len()));
        let (ra, rb) = std::thread::scope(|s| {
            let h = s.spawn(|| {
                b.iter()
                    .map(|p| self.evaluate(law, p))
                    .collect::<Result<Vec<_>, _>>()
            });
            let ra = a
                .iter()
                .map(|p| self.evaluate(law, p))
                .collect::<Result<Vec<_>, _>>();
            (ra, h.join().expect("evaluation thread"))
        });
        let mut out = ra?;
        out.extend(rb?);
        Ok(out)
    }

    /// Searches for the perturbation with the largest `score(error)` (e.g. the RMS %):
    /// every point of `candidates` (corners, random points), then, with `refine = Some(bound)`,
    /// a coordinate search from the worst point found (each error moved to −bound,
    /// −bound/2, 0, bound/2, bound in turn, kept when it makes things worse), at most
    /// `rounds` rounds. Returns every outcome evaluated, the worst last.
    pub fn worst_case(
        &self,
        law: &LawSpec,
        candidates: &[Perturbation],
        refine: Option<&Perturbation>,
        rounds: usize,
        score: impl Fn(&SpeedError) -> f64,
    ) -> Result<Vec<Outcome>, ParamError> {
        let mut all = self.evaluate_all(law, candidates)?;
        let key = |o: &Outcome| {
            let s = score(&o.error);
            if s.is_nan() { f64::INFINITY } else { s }
        };
        let mut worst = all
            .iter()
            .cloned()
            .max_by(|a, b| key(a).total_cmp(&key(b)))
            .expect("at least one candidate");
        if let Some(bound) = refine {
            for _ in 0..rounds {
                let mut improved = false;
                for i in (0..9).filter(|&i| bound.0[i] != 0.0) {
                    let cands: Vec<Perturbation> = [-1.0, -0.5, 0.0, 0.5, 1.0]
                        .iter()
                        .map(|f| {
                            let mut p = worst.perturbation;
                            p.0[i] = f * bound.0[i];
                            p
                        })
                        .filter(|p| *p != worst.perturbation)
                        .collect();
                    for o in self.evaluate_all(law, &cands)? {
                        if key(&o) > key(&worst) {
                            worst = o.clone();
                            improved = true;
                        }
                        all.push(o);
                    }
                }
                if !improved {
                    break;
                }
            }
        }
        all.push(worst);
        Ok(all)
    }
}

/// The score the goals are judged by: the larger of RMS/1 % and max/3 % (≤ 1 meets both).
pub fn goal_score(e: &SpeedError) -> f64 {
    (e.rms_pct / 1.0).max(e.max_pct / 3.0)
}
