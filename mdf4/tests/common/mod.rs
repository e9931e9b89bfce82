//! Helpers shared by the tests of hil-mdf4: layouts, values and scratch files.
#![allow(dead_code)]

use hil_mdf4::{Channel, Comment, Layout, Tool};
use std::path::PathBuf;

/// A fresh scratch file path for this test.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir()
        .join("hil-mdf4-tests")
        .join(format!("{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// A layout of `n` channels: `cycle`, `t` (the master), then `c2`…, with units and comments
/// that exercise XML escaping and non-ASCII text.
pub fn layout(n: usize) -> Layout {
    assert!(n >= 2);
    let mut channels = vec![
        Channel {
            name: "cycle".into(),
            unit: String::new(),
            comment: "cycle number k".into(),
        },
        Channel {
            name: "t".into(),
            unit: "s".into(),
            comment: "model time k·T".into(),
        },
    ];
    for i in 2..n {
        channels.push(Channel {
            name: format!("node{i}.port.sig<{i}>"),
            unit: ["rad/s", "N·m", "A", "", "V"][i % 5].into(),
            comment: format!("signal {i} & \"friends\""),
        });
    }
    Layout {
        channels,
        master: 1,
        group: "cycles".into(),
        group_comment: "one record per cycle".into(),
        comment: Comment {
            text: "a test file\nwith two lines <and> markup".into(),
            properties: vec![
                ("graph".into(), "graphs/x.ron".into()),
                ("status".into(), "recording".into()),
            ],
        },
        tool: Tool {
            id: "hil".into(),
            vendor: "hil project".into(),
            version: "0.1.0".into(),
            action: "written by a test".into(),
        },
        start_ns: 1_700_000_000_123_456_789,
    }
}

/// A deterministic stream of arbitrary f64 bit patterns (xorshift64*), mixed with the
/// values that break naive encoders: NaN, ±0, ±∞, subnormals, the extremes.
pub struct Values(u64);

impl Values {
    /// A stream from `seed`.
    pub fn new(seed: u64) -> Values {
        Values(seed | 1)
    }

    /// The next value.
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let r = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        match r % 16 {
            0 => f64::from_bits(r), // any bit pattern, NaN payloads included
            1 => [
                f64::NAN,
                -0.0,
                0.0,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::MIN_POSITIVE / 3.0,
                f64::MAX,
                f64::MIN,
            ][(r >> 8) as usize % 8],
            _ => (r as i64 as f64) * 1e-12,
        }
    }
}

/// `rows` rows of `n` values: `cycle` = k, `t` = k·1 ms, the rest from [`Values`].
pub fn rows(rows: usize, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut v = Values::new(seed);
    (0..rows)
        .map(|k| {
            let mut r = vec![k as f64, k as f64 * 1e-3];
            r.extend((2..n).map(|_| v.next()));
            r
        })
        .collect()
}

/// Writes `data` with `layout` to `path`, finished with `comment`.
pub fn write(
    path: &std::path::Path,
    layout: &Layout,
    data: &[Vec<f64>],
    comment: Option<&Comment>,
) {
    let mut w = hil_mdf4::create(path, layout).unwrap();
    for r in data {
        w.push(r).unwrap();
    }
    assert_eq!(w.rows(), data.len() as u64);
    w.finish(comment).unwrap();
}
