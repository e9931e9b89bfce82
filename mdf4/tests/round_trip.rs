//! Writer → reader: every channel comes back bit for bit, with its name, unit and comment;
//! the file comment carries the properties given at the start and at the finish.

mod common;

use common::*;
use hil_mdf4::Comment;

fn assert_same_bits(table: &hil_mdf4::Table, data: &[Vec<f64>]) {
    assert_eq!(table.rows(), data.len());
    for (j, c) in table.columns.iter().enumerate() {
        for (k, row) in data.iter().enumerate() {
            assert_eq!(
                c.values[k].to_bits(),
                row[j].to_bits(),
                "channel {} row {k}: {} read back as {}",
                c.name,
                row[j],
                c.values[k]
            );
        }
    }
}

#[test]
fn every_channel_reads_back_bit_for_bit() {
    let layout = layout(23);
    let data = rows(3001, 23, 7);
    let path = scratch("round_trip.mf4");
    let mut end = layout.comment.clone();
    end.set("status", "finished");
    end.set("rows", "3001");
    write(&path, &layout, &data, Some(&end));

    assert!(hil_mdf4::is_mdf(&path));
    let t = hil_mdf4::read(&path).unwrap();
    assert_eq!(t.unfinished, None);
    assert_eq!(t.program, "hil");
    assert_eq!(t.group, "cycles");
    assert_eq!(t.group_comment, "one record per cycle");
    assert_eq!(t.master, Some(1));
    assert!(t.skipped.is_empty(), "{:?}", t.skipped);
    assert_eq!(t.columns.len(), layout.channels.len());
    for (c, l) in t.columns.iter().zip(&layout.channels) {
        assert_eq!(
            (&c.name, &c.unit, &c.comment),
            (&l.name, &l.unit, &l.comment)
        );
    }
    assert_same_bits(&t, &data);
    // The finish rewrote the comment in place: the start's text, the end's properties.
    assert_eq!(t.comment, end);
    assert_eq!(t.comment.get("status"), Some("finished"));
}

#[test]
fn a_file_without_rows_and_a_finish_without_comment() {
    let layout = layout(4);
    let path = scratch("empty.mf4");
    write(&path, &layout, &[], None);
    let t = hil_mdf4::read(&path).unwrap();
    assert_eq!(t.rows(), 0);
    assert_eq!(t.columns.len(), 4);
    assert_eq!(
        t.comment, layout.comment,
        "no comment given: the start's stays"
    );
}

#[test]
fn a_comment_too_long_for_its_room_is_appended_and_linked() {
    let layout = layout(3);
    let data = rows(10, 3, 3);
    let path = scratch("long_comment.mf4");
    let mut end = layout.comment.clone();
    let long = "x".repeat(10_000);
    end.set("long", long.clone());
    write(&path, &layout, &data, Some(&end));
    let t = hil_mdf4::read(&path).unwrap();
    assert_eq!(t.comment.get("long"), Some(long.as_str()));
    assert_same_bits(&t, &data);
    // The new comment block lies after the records: the file grew by at least the text.
    let len = std::fs::metadata(&path).unwrap().len();
    assert!(len > 10_000 + 10 * 3 * 8, "{len} bytes");
}

#[test]
fn a_row_of_the_wrong_length_is_refused() {
    let path = scratch("wrong_row.mf4");
    let mut w = hil_mdf4::create(&path, &layout(3)).unwrap();
    let e = w.push(&[1.0, 2.0]).unwrap_err();
    assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
    assert!(e.to_string().contains("2 values for 3 channels"), "{e}");
    assert_eq!(w.rows(), 0);
}

#[test]
fn comments_survive_any_text() {
    let mut layout = layout(2);
    layout.comment = Comment {
        text: "graph: (a: \"<b>\", c: 'd' & e)\n\ttabbed".into(),
        properties: vec![("k&<>\"'".into(), "v\nw".into())],
    };
    let path = scratch("texts.mf4");
    write(&path, &layout, &rows(2, 2, 1), None);
    let t = hil_mdf4::read(&path).unwrap();
    assert_eq!(t.comment, layout.comment);
}

/// The blocks as laid out in a file, walked one after the other from the HD block:
/// (offset, id, length, link count).
fn blocks(bytes: &[u8]) -> Vec<(u64, String, u64, u64)> {
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    let mut out = Vec::new();
    let mut at = 64usize;
    while at + 24 <= bytes.len() {
        let id = String::from_utf8_lossy(&bytes[at..at + 4]).into_owned();
        let (len, links) = (u64_at(at + 8), u64_at(at + 16));
        out.push((at as u64, id, len, links));
        at += len as usize;
    }
    out
}

#[test]
fn blocks_have_the_lengths_and_links_of_mdf_4_1() {
    let layout = layout(5);
    let data = rows(7, 5, 3);
    let path = scratch("spec.mf4");
    write(&path, &layout, &data, None);
    let bytes = std::fs::read(&path).unwrap();
    // IDBLOCK (64 bytes): id_file, id_vers, id_prog, id_ver = 410, id_unfin_flags = 0.
    assert_eq!(&bytes[..8], b"MDF     ");
    assert_eq!(&bytes[8..16], b"4.10    ");
    assert_eq!(&bytes[16..24], b"hil     ");
    assert_eq!(u16::from_le_bytes([bytes[28], bytes[29]]), 410);
    assert_eq!(u16::from_le_bytes([bytes[60], bytes[61]]), 0);
    let blocks = blocks(&bytes);
    // Every block 8-byte aligned, and together they fill the file exactly.
    let end = blocks.last().map(|b| b.0 + b.2).unwrap();
    assert_eq!(end, bytes.len() as u64);
    for (at, id, len, _) in &blocks {
        assert_eq!(at % 8, 0, "{id} at {at}");
        assert!(id.starts_with("##"), "{id} at {at}");
        assert!(*len >= 24, "{id} at {at}");
    }
    // Fixed-size blocks of MDF 4.1: (id, length, links). The DT block holds the 7 records
    // of 5 f64 (280 bytes) after its 24-byte header.
    let fixed = [
        ("##HD", 104, 6),
        ("##FH", 56, 2),
        ("##DG", 64, 4),
        ("##CG", 104, 6),
        ("##CN", 160, 8),
        ("##DT", 24 + 280, 0),
    ];
    for (id, len, links) in fixed {
        let found: Vec<_> = blocks.iter().filter(|b| b.1 == id).collect();
        assert!(!found.is_empty(), "no {id} block");
        for b in found {
            assert_eq!((b.2, b.3), (len, links), "{id} at {}", b.0);
        }
    }
    let count = |id: &str| blocks.iter().filter(|b| b.1 == id).count();
    assert_eq!(count("##HD"), 1);
    assert_eq!(count("##CN"), 5, "one channel per column");
    assert_eq!(blocks[0].1, "##HD", "the HD block follows the ID block");
    assert_eq!(blocks.last().unwrap().1, "##DT", "the records come last");
    // CG: cg_cycle_count = 7, cg_data_bytes = 40, cg_inval_bytes = 0 (data after 6 links).
    let cg = blocks.iter().find(|b| b.1 == "##CG").unwrap().0 as usize;
    let data = cg + 24 + 6 * 8;
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    let u32_at = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
    assert_eq!(u64_at(data + 8), 7);
    assert_eq!(u32_at(data + 24), 40);
    assert_eq!(u32_at(data + 28), 0);
    // CN of the master: cn_type 2 (master), cn_sync_type 1 (time), cn_data_type 4 (IEEE 754
    // little endian), byte offset 8 (the second column), 64 bits.
    let cns: Vec<usize> = blocks
        .iter()
        .filter(|b| b.1 == "##CN")
        .map(|b| b.0 as usize)
        .collect();
    for (i, &cn) in cns.iter().enumerate() {
        let d = cn + 24 + 8 * 8;
        let master = i == layout.master;
        assert_eq!(
            bytes[d],
            if master { 2 } else { 0 },
            "cn_type of channel {i}"
        );
        assert_eq!(
            bytes[d + 1],
            if master { 1 } else { 0 },
            "cn_sync_type of {i}"
        );
        assert_eq!(bytes[d + 2], 4, "cn_data_type of {i}");
        assert_eq!(u32_at(d + 4), 8 * i as u32, "cn_byte_offset of {i}");
        assert_eq!(u32_at(d + 8), 64, "cn_bit_count of {i}");
    }
}
