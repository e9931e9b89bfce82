//! Opens a file with the Python package asammdf (an independent MDF reader), through
//! `asammdf_dump.py` beside this folder. Shared by the tests of hil-mdf4 and of the `hil`
//! binary (`tests/mdf4.rs` includes this file by path).
#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

/// What asammdf reads from `file` (the JSON of `asammdf_dump.py`), or `None` when asammdf
/// is not importable by `python3`: the test is then skipped, and this says so on stderr.
/// Under `CI=true` it fails instead: `.ci/run` installs asammdf, so a CI without it is
/// broken, not green.
pub fn dump(file: &Path, test: &str) -> Option<serde_json::Value> {
    let probe = Command::new("python3")
        .args(["-c", "import asammdf"])
        .output();
    let ci = std::env::var("CI").as_deref() == Ok("true");
    if ci && !probe.as_ref().is_ok_and(|o| o.status.success()) {
        panic!("{test}: python3 cannot import asammdf under CI=true; .ci/run installs it");
    }
    match probe {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            eprintln!(
                "skipped {test}: the Python package asammdf is not importable by python3 ({}); `pip install asammdf` runs this cross-check",
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
                    .trim()
            );
            return None;
        }
        Err(e) => {
            eprintln!(
                "skipped {test}: python3 cannot be started ({e}); the asammdf cross-check needs python3 with asammdf"
            );
            return None;
        }
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join(
        if Path::new(env!("CARGO_MANIFEST_DIR")).join("mdf4").is_dir() {
            "mdf4/tests/asammdf_dump.py"
        } else {
            "tests/asammdf_dump.py"
        },
    );
    let out = Command::new("python3")
        .arg(&script)
        .arg(file)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "asammdf could not open {}: {}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).expect("the dump is JSON"))
}

/// The values asammdf read for a channel (`hex`: little-endian f64 bytes), as f64.
pub fn values(channel: &serde_json::Value, key: &str) -> Vec<f64> {
    let hex = channel[key].as_str().expect("hex string");
    (0..hex.len() / 16)
        .map(|i| {
            let mut b = [0u8; 8];
            for (j, byte) in b.iter_mut().enumerate() {
                let at = 16 * i + 2 * j;
                *byte = u8::from_str_radix(&hex[at..at + 2], 16).expect("hex");
            }
            f64::from_le_bytes(b)
        })
        .collect()
}
