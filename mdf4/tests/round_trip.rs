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
