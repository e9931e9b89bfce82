//! Seeded, deterministic random generators written here (no dependency, same bits on every
//! platform): splitmix64, a stateless hash to uniform numbers, Gaussian samples
//! (Box–Muller) and maximal-length LFSRs for PRBS signals.

use std::f64::consts::PI;

/// splitmix64: one step of the generator; returns the new state's output.
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Stateless hash of (seed, k) to a uniform f64 in (0, 1).
pub fn hash_uniform(seed: u64, k: u64) -> f64 {
    let mut s = seed ^ k.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    let a = splitmix64(&mut s);
    ((a >> 11) as f64 + 0.5) / (1u64 << 53) as f64
}

/// A seeded Gaussian generator (splitmix64 + Box–Muller), deterministic.
#[derive(Clone, Debug)]
pub struct Gaussian {
    state: u64,
    spare: Option<f64>,
}

impl Gaussian {
    /// Generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Gaussian {
            state: seed,
            spare: None,
        }
    }

    /// Uniform sample in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        ((splitmix64(&mut self.state) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal sample.
    pub fn sample(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        self.spare = Some(r * (2.0 * PI * u2).sin());
        r * (2.0 * PI * u2).cos()
    }
}

/// Feedback taps (1-based bit positions) of maximal-length LFSRs, orders 2..=32.
const LFSR_TAPS: [&[u32]; 31] = [
    &[2, 1],
    &[3, 2],
    &[4, 3],
    &[5, 3],
    &[6, 5],
    &[7, 6],
    &[8, 6, 5, 4],
    &[9, 5],
    &[10, 7],
    &[11, 9],
    &[12, 6, 4, 1],
    &[13, 4, 3, 1],
    &[14, 5, 3, 1],
    &[15, 14],
    &[16, 15, 13, 4],
    &[17, 14],
    &[18, 11],
    &[19, 6, 2, 1],
    &[20, 17],
    &[21, 19],
    &[22, 21],
    &[23, 18],
    &[24, 23, 22, 17],
    &[25, 22],
    &[26, 6, 2, 1],
    &[27, 5, 2, 1],
    &[28, 25],
    &[29, 27],
    &[30, 6, 4, 1],
    &[31, 28],
    &[32, 22, 2, 1],
];

/// A maximal-length Fibonacci LFSR.
#[derive(Clone, Debug)]
pub struct Lfsr {
    order: u32,
    init: u64,
    state: u64,
}

impl Lfsr {
    /// Register of `order` bits (2..=32) seeded from `seed` (never all-zero).
    pub fn new(order: u32, seed: u64) -> Self {
        let order = order.clamp(2, 32);
        let mask = (1u64 << order) - 1;
        let mut s = seed;
        let mut init = splitmix64(&mut s) & mask;
        if init == 0 {
            init = 1;
        }
        Lfsr {
            order,
            init,
            state: init,
        }
    }

    /// Period in bits, 2^order − 1.
    pub fn period(&self) -> u64 {
        (1u64 << self.order) - 1
    }

    /// Next output bit.
    pub fn next_bit(&mut self) -> bool {
        let taps = LFSR_TAPS[(self.order - 2) as usize];
        let fb = taps
            .iter()
            .fold(0u64, |acc, &t| acc ^ ((self.state >> (t - 1)) & 1));
        self.state = ((self.state << 1) | fb) & ((1u64 << self.order) - 1);
        fb == 1
    }

    /// Restarts from the seeded state.
    pub fn reset(&mut self) {
        self.state = self.init;
    }
}
