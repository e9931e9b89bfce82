//! Files that are not finished, cut short or not MDF at all: what is readable is read, and
//! every refusal names the file and what is wrong.

mod common;

use common::*;

/// Writes `rows` rows without finishing, as a killed run leaves the file: the bytes on disk
/// after the last flush, copied to `copy`.
fn killed(rows_written: &[Vec<f64>], name: &str) -> std::path::PathBuf {
    let layout = layout(rows_written[0].len());
    let path = scratch(&format!("{name}.live.mf4"));
    let mut w = hil_mdf4::create(&path, &layout).unwrap();
    for r in rows_written {
        w.push(r).unwrap();
    }
    w.flush().unwrap();
    let copy = scratch(&format!("{name}.mf4"));
    std::fs::copy(&path, &copy).unwrap();
    // Dropping the writer unfinished leaves the file as it is: still unfinalized.
    drop(w);
    let id = std::fs::read(&path).unwrap();
    assert_eq!(&id[..8], b"UnFinMF ");
    copy
}

#[test]
fn a_killed_run_reads_up_to_its_last_flushed_row() {
    let data = rows(500, 6, 11);
    let path = killed(&data, "killed");
    let t = hil_mdf4::read(&path).unwrap();
    assert_eq!(t.rows(), 500);
    for (j, c) in t.columns.iter().enumerate() {
        for (k, r) in data.iter().enumerate() {
            assert_eq!(c.values[k].to_bits(), r[j].to_bits());
        }
    }
    let note = t.unfinished.expect("marked unfinished");
    assert!(
        note.contains("not finalized") && note.contains("500 rows"),
        "{note}"
    );
    assert_eq!(t.comment.get("status"), Some("recording"));
}

#[test]
fn an_incomplete_last_row_is_dropped_and_said() {
    let data = rows(40, 5, 12);
    let path = killed(&data, "cut_row");
    let len = std::fs::metadata(&path).unwrap().len();
    // Cut 13 bytes into the last row (5 channels × 8 bytes = 40 bytes a row).
    let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    f.set_len(len - 40 + 13).unwrap();
    let t = hil_mdf4::read(&path).unwrap();
    assert_eq!(t.rows(), 39);
    let note = t.unfinished.unwrap();
    assert!(
        note.contains("13 bytes of an incomplete last row"),
        "{note}"
    );
}

#[test]
fn a_finished_file_cut_short_is_refused_as_truncated() {
    let layout = layout(4);
    let data = rows(100, 4, 13);
    let path = scratch("truncated.mf4");
    write(&path, &layout, &data, None);
    let len = std::fs::metadata(&path).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(len - 100)
        .unwrap();
    let e = hil_mdf4::read(&path).unwrap_err();
    let s = e.to_string();
    assert!(s.starts_with(&path.display().to_string()), "{s}");
    assert!(s.contains("truncated"), "{s}");
    // Cut inside the metadata: the block that runs past the end is named.
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(300)
        .unwrap();
    let s = hil_mdf4::read(&path).unwrap_err().to_string();
    assert!(s.contains("truncated") && s.contains("byte"), "{s}");
}

#[test]
fn a_csv_trace_is_recognised_and_named() {
    let path = scratch("trace_really.mf4");
    std::fs::write(&path, "cycle,t,rig.state.omega\n0,0,0\n1,0.001,0.5\n").unwrap();
    assert!(!hil_mdf4::is_mdf(&path));
    let e = hil_mdf4::read(&path).unwrap_err();
    assert_eq!(e.path, path);
    assert_eq!(e.offset, None);
    let s = e.to_string();
    assert!(
        s.contains("CSV trace") && s.contains("cycle,t,rig.state.omega"),
        "{s}"
    );
}

#[test]
fn other_files_are_refused_with_what_they_are() {
    let empty = scratch("empty_file.mf4");
    std::fs::write(&empty, b"").unwrap();
    let s = hil_mdf4::read(&empty).unwrap_err().to_string();
    assert!(s.contains("empty"), "{s}");

    let binary = scratch("binary.mf4");
    std::fs::write(&binary, [0x89u8, b'P', b'N', b'G', 13, 10, 26, 10, 0, 0]).unwrap();
    let s = hil_mdf4::read(&binary).unwrap_err().to_string();
    assert!(s.contains("not an MDF 4 file") && s.contains("89"), "{s}");

    let short = scratch("short.mf4");
    std::fs::write(&short, b"MDF     4.10").unwrap();
    let s = hil_mdf4::read(&short).unwrap_err().to_string();
    assert!(s.contains("fewer than the 64"), "{s}");

    let mut v3 = b"MDF     3.30    hil     ".to_vec();
    v3.resize(64, 0);
    v3[28..30].copy_from_slice(&330u16.to_le_bytes());
    let old = scratch("v3.mf4");
    std::fs::write(&old, &v3).unwrap();
    let s = hil_mdf4::read(&old).unwrap_err().to_string();
    assert!(s.contains("MDF 3.30") && s.contains("convert"), "{s}");

    let missing = scratch("does_not_exist.mf4");
    let s = hil_mdf4::read(&missing).unwrap_err().to_string();
    assert!(s.contains("cannot open"), "{s}");
}

#[test]
fn a_link_to_the_wrong_place_is_named() {
    let layout = layout(3);
    let path = scratch("bad_link.mf4");
    write(&path, &layout, &rows(5, 3, 2), None);
    let mut b = std::fs::read(&path).unwrap();
    // hd_dg_first (HD at 64, first link at 64 + 24) now points at the HD block itself.
    b[88..96].copy_from_slice(&64u64.to_le_bytes());
    std::fs::write(&path, &b).unwrap();
    let s = hil_mdf4::read(&path).unwrap_err().to_string();
    assert!(
        s.contains("byte 64") && s.contains("DG (data group)") && s.contains("##HD"),
        "{s}"
    );
}

#[test]
fn any_cut_or_flipped_byte_is_read_or_refused_never_a_panic() {
    use std::os::unix::fs::FileExt;
    let layout = layout(4);
    let data = rows(20, 4, 5);
    let path = scratch("whole.mf4");
    write(&path, &layout, &data, None);
    let whole = std::fs::read(&path).unwrap();
    let damaged = scratch("damaged.mf4");
    let records = 20 * 4 * 8;
    // Every length short of the whole file (cut in place, one length after the other): the
    // finalized marks promise more than is there, so each is refused, naming the file.
    std::fs::write(&damaged, &whole).unwrap();
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(&damaged)
        .unwrap();
    for len in (0..whole.len()).rev() {
        file.set_len(len as u64).unwrap();
        let r = std::panic::catch_unwind(|| hil_mdf4::read(&damaged));
        let e = r
            .unwrap_or_else(|_| panic!("cut to {len} bytes: the reader panicked"))
            .expect_err(&format!(
                "cut to {len} of {} bytes read as whole",
                whole.len()
            ));
        assert_eq!(e.path, damaged);
        assert!(!e.message.is_empty());
    }
    // Every byte of the blocks before the records set to 0xff, 0x00 or 0x80 in turn: read
    // or refused, never a panic (nor an overflow: tests run with overflow checks).
    std::fs::write(&damaged, &whole).unwrap();
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(&damaged)
        .unwrap();
    for at in 0..whole.len() - records {
        for byte in [0xff, 0x00, 0x80] {
            file.write_all_at(&[byte], at as u64).unwrap();
            let r = std::panic::catch_unwind(|| hil_mdf4::read(&damaged));
            assert!(
                r.is_ok(),
                "byte {at} set to {byte:#04x}: the reader panicked"
            );
        }
        file.write_all_at(&whole[at..at + 1], at as u64).unwrap();
    }
}
