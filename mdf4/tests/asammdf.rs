//! The files this crate writes, opened by asammdf (an independent reader of MDF): every
//! channel equal bit for bit, with its unit and comment; the master, the file comment and
//! the file history as written. Skipped, saying so, where asammdf is not installed.

mod asammdf_support;
mod common;

use asammdf_support::{dump, values};
use common::*;

fn check(
    path: &std::path::Path,
    layout: &hil_mdf4::Layout,
    data: &[Vec<f64>],
    status: &str,
    test: &str,
) {
    let Some(d) = dump(path, test) else { return };
    assert_eq!(d["version"], "4.10");
    assert_eq!(d["program"], "hil");
    assert_eq!(d["description"], layout.comment.text.as_str());
    assert_eq!(d["properties"]["graph"], "graphs/x.ron");
    assert_eq!(d["properties"]["status"], status);
    let history = d["history"][0].as_str().unwrap();
    assert!(history.contains("<tool_id>hil</tool_id>"), "{history}");
    let groups = d["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 1);
    let g = &groups[0];
    assert_eq!(g["name"], "cycles");
    assert_eq!(g["master"], "t");
    assert_eq!(g["cycles"], data.len());
    let channels = g["channels"].as_array().unwrap();
    assert_eq!(channels.len(), layout.channels.len());
    for (j, (c, l)) in channels.iter().zip(&layout.channels).enumerate() {
        assert_eq!(c["name"], l.name.as_str());
        assert_eq!(c["unit"], l.unit.as_str(), "unit of {}", l.name);
        assert_eq!(c["comment"], l.comment.as_str(), "comment of {}", l.name);
        assert_eq!(c["dtype"], "float64");
        let v = values(c, "hex");
        assert_eq!(v.len(), data.len(), "rows of {}", l.name);
        for (k, row) in data.iter().enumerate() {
            assert_eq!(v[k].to_bits(), row[j].to_bits(), "{} row {k}", l.name);
        }
        // asammdf's time axis is the master channel `t`.
        let ts = values(c, "timestamps_hex");
        for (k, row) in data.iter().enumerate() {
            assert_eq!(
                ts[k].to_bits(),
                row[1].to_bits(),
                "time of {} row {k}",
                l.name
            );
        }
    }
}

#[test]
fn asammdf_reads_every_channel_bit_for_bit() {
    let layout = layout(17);
    let data = rows(2500, 17, 21);
    let path = scratch("asammdf.mf4");
    let mut end = layout.comment.clone();
    end.set("status", "finished");
    write(&path, &layout, &data, Some(&end));
    check(
        &path,
        &layout,
        &data,
        "finished",
        "asammdf_reads_every_channel_bit_for_bit",
    );
}

#[test]
fn asammdf_reads_a_killed_recording() {
    let layout = layout(5);
    let data = rows(777, 5, 22);
    let path = scratch("asammdf_killed.mf4");
    let mut w = hil_mdf4::create(&path, &layout).unwrap();
    for r in &data {
        w.push(r).unwrap();
    }
    w.flush().unwrap();
    let copy = scratch("asammdf_killed_copy.mf4");
    std::fs::copy(&path, &copy).unwrap();
    // Half a row more, as a kill in the middle of a write leaves it.
    let mut bytes = std::fs::read(&copy).unwrap();
    bytes.extend_from_slice(&[0x55; 20]);
    std::fs::write(&copy, &bytes).unwrap();
    check(
        &copy,
        &layout,
        &data,
        "recording",
        "asammdf_reads_a_killed_recording",
    );
    let ours = hil_mdf4::read(&copy).unwrap();
    assert_eq!(ours.rows(), data.len());
}
