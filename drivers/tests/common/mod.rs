//! Fake sysfs trees for the PA228 tests, written file by file as the kernel shows them
//! (IIO: `name`, `out_voltageN_raw`, `out_voltage_scale`, `out_voltage_offset`,
//! `in_voltageN_raw`; counter: `name`, `countN/{count,function,function_available,ceiling,
//! enable,direction,name}`, `signalZ/{signal,name}`), with the kernel's modes: 0644 for
//! writable attributes, 0444 for read-only ones.
#![allow(dead_code)]

pub mod fake_rig;

use hil_drivers::pa228::Pa228Config;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// A temporary device root, removed on drop.
pub struct Tree {
    /// The device root (stands for `/`).
    pub root: PathBuf,
}

impl Tree {
    /// A fresh, empty root on tmpfs (`/dev/shm`, else the temp folder), like sysfs in memory.
    pub fn new(tag: &str) -> Tree {
        let shm = Path::new("/dev/shm");
        if shm.is_dir() {
            Tree::under(shm, tag)
        } else {
            Tree::under(&std::env::temp_dir(), tag)
        }
    }

    /// A fresh, empty root under `base` (e.g. `/dev/shm`).
    pub fn under(base: &Path, tag: &str) -> Tree {
        static N: AtomicU32 = AtomicU32::new(0);
        let root = base.join(format!(
            "hil-pa228-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        Tree { root }
    }

    /// Path of `rel` (relative to the root, like `sys/bus/...`).
    pub fn path(&self, rel: &str) -> PathBuf {
        self.root.join(rel)
    }

    /// Writes `text` to `rel` exactly (creating folders) and sets its mode.
    pub fn file(&self, rel: &str, text: &str, mode: u32) -> PathBuf {
        let p = self.path(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        if p.exists() {
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        }
        std::fs::write(&p, text).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        p
    }

    /// Replaces the value of an existing file, keeping its mode (as the hardware would
    /// change it).
    pub fn set(&self, rel: &str, text: &str) {
        let p = self.path(rel);
        if let Err(e) = std::fs::write(&p, text) {
            assert_eq!(
                e.kind(),
                std::io::ErrorKind::PermissionDenied,
                "{}: {e}",
                p.display()
            );
            let mode = std::fs::metadata(&p).unwrap().permissions().mode();
            self.file(rel, text, mode & 0o777);
        }
    }

    /// Writes `text` (a value and its newline) over the start of the existing file `rel`
    /// without truncating it, keeping its mode: one `pwrite` at offset 0, so that a driver
    /// reading the file at the same time never sees it empty (only the first line counts).
    pub fn poke(&self, rel: &str, text: &str) {
        use std::os::unix::fs::FileExt;
        let p = self.path(rel);
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        let open = || std::fs::OpenOptions::new().write(true).open(&p);
        let f = open().or_else(|_| {
            // A read-only attribute (an ADC value): writable for a moment, as hardware
            // would change it.
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
            let f = open();
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
            f
        });
        let f = f.unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert_eq!(f.write_at(text.as_bytes(), 0).unwrap(), text.len());
    }

    /// The first line of `rel` (a value file's value).
    pub fn value(&self, rel: &str) -> String {
        std::fs::read_to_string(self.path(rel))
            .unwrap()
            .lines()
            .next()
            .unwrap_or("")
            .to_string()
    }

    /// The first line of `rel` as an integer.
    pub fn int(&self, rel: &str) -> i64 {
        self.value(rel).parse().unwrap()
    }

    /// Removes a file.
    pub fn remove(&self, rel: &str) {
        std::fs::remove_file(self.path(rel)).unwrap();
    }
}

impl Drop for Tree {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

/// A bipolar 16-bit ±10 V DAC: scale 20000/65536 mV per code as the kernel prints it
/// (IIO_VAL_INT_PLUS_NANO), offset −32768.
pub const DAC_SCALE: &str = "0.305175781";
/// The DAC offset, codes.
pub const DAC_OFFSET: &str = "-32768";
/// A 12-bit 3.3 V ADC: 3300/4096 mV per code.
pub const ADC_SCALE: &str = "0.805664062";

/// An IIO DAC `iio:deviceN` named `name` with `channels` output channels at `raw`, a
/// shared scale and offset.
pub fn iio_dac(t: &Tree, dev: &str, name: &str, channels: u32, raw: &str) {
    let d = format!("sys/bus/iio/devices/{dev}");
    t.file(&format!("{d}/name"), &format!("{name}\n"), 0o444);
    for ch in 0..channels {
        t.file(
            &format!("{d}/out_voltage{ch}_raw"),
            &format!("{raw}\n"),
            0o644,
        );
    }
    t.file(
        &format!("{d}/out_voltage_scale"),
        &format!("{DAC_SCALE}\n"),
        0o444,
    );
    t.file(
        &format!("{d}/out_voltage_offset"),
        &format!("{DAC_OFFSET}\n"),
        0o444,
    );
}

/// An IIO ADC named `name` with `channels` input channels reading `raw`, a shared scale
/// and no offset (the kernel omits a zero offset).
pub fn iio_adc(t: &Tree, dev: &str, name: &str, channels: u32, raw: &str) {
    let d = format!("sys/bus/iio/devices/{dev}");
    t.file(&format!("{d}/name"), &format!("{name}\n"), 0o444);
    for ch in 0..channels {
        t.file(
            &format!("{d}/in_voltage{ch}_raw"),
            &format!("{raw}\n"),
            0o444,
        );
    }
    t.file(
        &format!("{d}/in_voltage_scale"),
        &format!("{ADC_SCALE}\n"),
        0o444,
    );
}

/// The functions a quadrature counter such as the 104-QUAD-8 offers, one per line.
pub const FUNCTIONS: &str = "pulse-direction\nquadrature x1 a\nquadrature x1 b\nquadrature x2 a\nquadrature x2 b\nquadrature x4\n";

/// A counter `counterN` named `name` with one count `count0` at `count`, ceiling
/// `ceiling`, function `function`, enable `enable`, and signals A, B and Index.
pub fn counter(
    t: &Tree,
    dev: &str,
    name: &str,
    count: &str,
    ceiling: &str,
    function: &str,
    enable: &str,
) {
    let d = format!("sys/bus/counter/devices/{dev}");
    t.file(&format!("{d}/name"), &format!("{name}\n"), 0o444);
    t.file(&format!("{d}/num_counts"), "1\n", 0o444);
    t.file(&format!("{d}/num_signals"), "3\n", 0o444);
    let c = format!("{d}/count0");
    t.file(&format!("{c}/name"), "Channel 1 Count\n", 0o444);
    t.file(&format!("{c}/count"), &format!("{count}\n"), 0o644);
    t.file(&format!("{c}/function"), &format!("{function}\n"), 0o644);
    t.file(&format!("{c}/function_available"), FUNCTIONS, 0o444);
    t.file(&format!("{c}/ceiling"), &format!("{ceiling}\n"), 0o644);
    t.file(&format!("{c}/enable"), &format!("{enable}\n"), 0o644);
    t.file(&format!("{c}/direction"), "forward\n", 0o444);
    for (z, n) in ["Channel 1 A", "Channel 1 B", "Index 1"].iter().enumerate() {
        t.file(&format!("{d}/signal{z}/name"), &format!("{n}\n"), 0o444);
        t.file(&format!("{d}/signal{z}/signal"), "low\n", 0o444);
    }
}

/// The devices of `params/pa228_hardware.ron`: DACs `dac0` and `dac1` (2 channels each, at
/// `dac_raw`), counters `counter0` and `counter1` (32-bit ceiling, already in x4, enabled).
pub fn hardware_example(t: &Tree, dac_raw: &str) {
    iio_dac(t, "iio:device0", "dac0", 2, dac_raw);
    iio_dac(t, "iio:device1", "dac1", 2, dac_raw);
    // An IIO trigger lives in the same folder; it is not a device.
    t.file("sys/bus/iio/devices/trigger0/name", "dac0\n", 0o444);
    counter(
        t,
        "counter0",
        "counter0",
        "0",
        "4294967295",
        "quadrature x4",
        "1",
    );
    counter(
        t,
        "counter1",
        "counter1",
        "0",
        "4294967295",
        "quadrature x4",
        "1",
    );
}

/// Paths of the value files of the example tree.
pub const DAC0: &str = "sys/bus/iio/devices/iio:device0/out_voltage0_raw";
/// Load-motor DAC channel.
pub const DAC1: &str = "sys/bus/iio/devices/iio:device1/out_voltage0_raw";
/// Actuator count.
pub const COUNT0: &str = "sys/bus/counter/devices/counter0/count0/count";
/// Load-motor count.
pub const COUNT1: &str = "sys/bus/counter/devices/counter1/count0/count";

/// The zero-current code of the example DACs for a zero offset of `z` V:
/// round(1000·z/scale − offset), computed here from the kernel's formula.
pub fn zero_code(z: f64) -> i64 {
    let scale: f64 = DAC_SCALE.parse().unwrap();
    let offset: f64 = DAC_OFFSET.parse().unwrap();
    (1000.0 * z / scale - offset).round() as i64
}

/// Waits until `cond` holds, up to `secs`; true when it did.
pub fn wait_for(secs: f64, mut cond: impl FnMut() -> bool) -> bool {
    let end = std::time::Instant::now() + std::time::Duration::from_secs_f64(secs);
    while std::time::Instant::now() < end {
        if cond() {
            return true;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    cond()
}

/// The repository root (these helpers serve the tests of `drivers/` and of the root
/// package).
pub fn repo() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    if manifest.join("params").is_dir() {
        manifest.to_path_buf()
    } else {
        manifest.parent().unwrap().to_path_buf()
    }
}

/// Text of the example configuration.
pub fn example_text() -> String {
    std::fs::read_to_string(repo().join("params/pa228_hardware.ron")).unwrap()
}

/// The example configuration.
pub fn example() -> Pa228Config {
    Pa228Config::load(&repo().join("params/pa228_hardware.ron")).unwrap()
}

/// The example with `from` replaced by `to` in its text (each must occur).
pub fn example_with(edits: &[(&str, &str)]) -> Pa228Config {
    let mut s = example_text();
    for (from, to) in edits {
        assert!(s.contains(from), "`{from}` not in the example");
        s = s.replacen(from, to, 1);
    }
    Pa228Config::parse(&s, Path::new("edited.ron")).unwrap()
}
