//! The streaming writer: one data group with one channel group whose record is one row of
//! f64 channels, one of them the master (time, s).
//!
//! Layout of a file, in order (ASAM MDF 4.1 block names):
//!
//! | block | what |
//! |---|---|
//! | ID (offset 0) | `UnFinMF ` while recording, `MDF     ` once finished; version 4.10 |
//! | HD (offset 64) | start time (UTC ns), links to DG, FH and the file comment |
//! | FH + MD | the file history entry: the tool that wrote the file (`<FHcomment>`) |
//! | MD | the file comment (`<HDcomment>`), with room reserved to rewrite it at the end |
//! | DG | one data group, record ids of 0 bytes (a sorted file) |
//! | CG + TX | one channel group: its name, comment, record length, cycle count |
//! | CN + TX… | one channel per column: name, unit, comment; `cn_type` master for the time |
//! | DT | the records, appended while the run goes: last in the file |
//!
//! While recording, the ID block says `UnFinMF ` with `id_unfin_flags` bits 0 (cycle
//! counters to update) and 2 (length of the last DT block to update): the spec's way of
//! marking a file whose last data block grows. [`Writer::finish`] writes the DT length and
//! the cycle count, rewrites the file comment, then marks the file finalized. A file from a
//! killed run keeps the unfinalized marks; readers that follow the spec (this crate's
//! reader, asammdf) then take the rows from the file's length and drop a last, incomplete
//! row. Rows still in the output buffer when the process died are lost.

use crate::block::*;
use crate::comment::{Comment, Tool};
use std::io::{self, Seek, SeekFrom, Write};

/// One channel (column) of the records: an f64.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// Name (`cn_tx_name`).
    pub name: String,
    /// SI unit (`cn_md_unit`, a TX block); empty: dimensionless (no unit block).
    pub unit: String,
    /// What it is (`cn_md_comment`, a TX block); empty: none.
    pub comment: String,
}

/// What a file holds, given when it is created.
#[derive(Debug, Clone)]
pub struct Layout {
    /// The channels of a record, in order (byte offset 8·i).
    pub channels: Vec<Channel>,
    /// Index of the master channel in `channels`: time, s (`cn_sync_type` time).
    pub master: usize,
    /// Name of the channel group (`cg_tx_acq_name`).
    pub group: String,
    /// Comment of the channel group (`cg_md_comment`).
    pub group_comment: String,
    /// The file comment written at the start (can be rewritten by [`Writer::finish`]).
    pub comment: Comment,
    /// The tool that writes the file (FH block).
    pub tool: Tool,
    /// Start of the recording, ns since 1970-01-01 UTC (`hd_start_time_ns`).
    pub start_ns: u64,
}

/// Bytes reserved after the file comment so that [`Writer::finish`] can rewrite it in place.
const COMMENT_RESERVE: usize = 4096;

/// A file being written. Rows go to `out` as they come ([`Writer::push`]).
pub struct Writer<W: Write + Seek> {
    out: W,
    channels: usize,
    rows: u64,
    cg: u64,
    dt: u64,
    hd_comment: u64,
    hd_comment_room: usize,
    record: Vec<u8>,
}

/// Lays blocks out one after the other from offset 0 and patches links between them.
struct Arena(Vec<u8>);

impl Arena {
    fn push(&mut self, b: Block) -> u64 {
        let at = self.0.len() as u64;
        b.encode(&mut self.0);
        at
    }
    fn link(&mut self, block: u64, index: usize, target: u64) {
        let at = link_at(block, index) as usize;
        self.0[at..at + 8].copy_from_slice(&target.to_le_bytes());
    }
    fn text(&mut self, id: &[u8; 4], text: &str) -> u64 {
        if text.is_empty() {
            0
        } else {
            self.push(Block::text(id, text, 0))
        }
    }
}

impl<W: Write + Seek> Writer<W> {
    /// Writes every block but the records to `out` (positioned at its start): the file is
    /// then a valid unfinalized MDF 4.10 file with no rows.
    pub fn new(mut out: W, layout: &Layout) -> io::Result<Writer<W>> {
        let n = layout.channels.len();
        if n == 0 || layout.master >= n {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "an MDF layout needs at least one channel and a master among them (master {} of {n})",
                    layout.master
                ),
            ));
        }
        let mut a = Arena(Vec::with_capacity(4096 + 256 * n));
        // IDBLOCK: id_file, id_vers, id_prog, 4 reserved, id_ver, 30 reserved,
        // id_unfin_flags, id_custom_unfin_flags.
        let mut prog = [b' '; 8];
        for (p, b) in prog.iter_mut().zip(layout.tool.id.bytes()) {
            *p = b;
        }
        a.0.extend_from_slice(ID_UNFINISHED);
        a.0.extend_from_slice(ID_VERSION);
        a.0.extend_from_slice(&prog);
        let id_rest = Fields::default()
            .zeros(4)
            .u16(ID_VERSION_NUMBER)
            .zeros(30)
            .u16(UNFIN_CG_COUNTERS | UNFIN_DT_LENGTH)
            .u16(0);
        a.0.extend_from_slice(&id_rest.0);
        debug_assert_eq!(a.0.len() as u64, ID_LEN);

        // HDBLOCK data: hd_start_time_ns, hd_tz_offset_min, hd_dst_offset_min,
        // hd_time_flags (0: UTC), hd_time_class (0: local PC clock), hd_flags, reserved,
        // hd_start_angle_rad, hd_start_distance_m.
        let hd_data = Fields::default()
            .u64(layout.start_ns)
            .u16(0)
            .u16(0)
            .u8(0)
            .u8(0)
            .u8(0)
            .u8(0)
            .f64(0.0)
            .f64(0.0);
        let hd = a.push(Block::new(b"##HD", HD_LINKS, hd_data.0));
        // FHBLOCK data: fh_time_ns, fh_tz_offset_min, fh_dst_offset_min, fh_time_flags,
        // 3 reserved.
        let fh_data = Fields::default()
            .u64(layout.start_ns)
            .u16(0)
            .u16(0)
            .u8(0)
            .zeros(3);
        let fh = a.push(Block::new(b"##FH", FH_LINKS, fh_data.0));
        let fh_md = a.push(Block::text(b"##MD", &layout.tool.fh_xml(), 0));
        a.link(fh, 1, fh_md);
        a.link(hd, HD_FH_FIRST, fh);
        let xml = layout.comment.hd_xml();
        let hd_comment = a.push(Block::text(b"##MD", &xml, COMMENT_RESERVE));
        let hd_comment_room = xml.len() + 1 + COMMENT_RESERVE;
        a.link(hd, HD_MD_COMMENT, hd_comment);

        // DGBLOCK data: dg_rec_id_size (0: one channel group, no record ids), 7 reserved.
        let dg = a.push(Block::new(
            b"##DG",
            DG_LINKS,
            Fields::default().u8(0).zeros(7).0,
        ));
        a.link(hd, HD_DG_FIRST, dg);
        // CGBLOCK data: cg_record_id, cg_cycle_count, cg_flags, cg_path_separator,
        // 4 reserved, cg_data_bytes, cg_inval_bytes.
        let cg_data = Fields::default()
            .u64(0)
            .u64(0)
            .u16(0)
            .u16(0)
            .zeros(4)
            .u32(8 * n as u32)
            .u32(0);
        let cg = a.push(Block::new(b"##CG", CG_LINKS, cg_data.0));
        a.link(dg, 1, cg);
        let name = a.text(b"##TX", &layout.group);
        a.link(cg, 2, name);
        let comment = a.text(b"##TX", &layout.group_comment);
        a.link(cg, 5, comment);

        let mut prev: Option<u64> = None;
        for (i, c) in layout.channels.iter().enumerate() {
            let master = i == layout.master;
            // CNBLOCK data: cn_type, cn_sync_type, cn_data_type, cn_bit_offset,
            // cn_byte_offset, cn_bit_count, cn_flags, cn_inval_bit_pos, cn_precision,
            // reserved, cn_attachment_count, cn_val_range_min/max, cn_limit_min/max,
            // cn_limit_ext_min/max. No conversion block: the raw f64 is the physical value.
            let cn_data = Fields::default()
                .u8(if master { CN_TYPE_MASTER } else { CN_TYPE_DATA })
                .u8(if master { CN_SYNC_TIME } else { 0 })
                .u8(CN_FLOAT_LE)
                .u8(0)
                .u32(8 * i as u32)
                .u32(64)
                .u32(0)
                .u32(0)
                .u8(0)
                .u8(0)
                .u16(0)
                .zeros(6 * 8);
            let cn = a.push(Block::new(b"##CN", CN_LINKS, cn_data.0));
            match prev {
                None => a.link(cg, 1, cn),
                Some(p) => a.link(p, 0, cn),
            }
            prev = Some(cn);
            let name = a.push(Block::text(b"##TX", &c.name, 0));
            a.link(cn, 2, name);
            let unit = a.text(b"##TX", &c.unit);
            a.link(cn, 6, unit);
            let comment = a.text(b"##TX", &c.comment);
            a.link(cn, 7, comment);
        }
        // DTBLOCK: the header only; records follow. Its length is written by `finish`.
        let dt = a.push(Block::new(b"##DT", 0, Vec::new()));
        a.link(dg, 2, dt);
        out.write_all(&a.0)?;
        Ok(Writer {
            out,
            channels: n,
            rows: 0,
            cg,
            dt,
            hd_comment,
            hd_comment_room,
            record: Vec::with_capacity(8 * n),
        })
    }

    /// Appends one record: `row[i]` is the value of channel i.
    pub fn push(&mut self, row: &[f64]) -> io::Result<()> {
        if row.len() != self.channels {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "a row of {} values for {} channels",
                    row.len(),
                    self.channels
                ),
            ));
        }
        self.record.clear();
        for v in row {
            self.record.extend_from_slice(&v.to_le_bytes());
        }
        self.out.write_all(&self.record)?;
        self.rows += 1;
        Ok(())
    }

    /// Rows appended so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Hands the buffered rows to the operating system (they then survive a killed process).
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Finalizes the file: the DT length and the cycle count, then `comment` (when given)
    /// as the new file comment (in place when it fits the room reserved, else as a new MD
    /// block after the records), then the ID block's finalized marks. Returns the output.
    pub fn finish(mut self, comment: Option<&Comment>) -> io::Result<W> {
        let records = self.rows * 8 * self.channels as u64;
        let end = self.dt + HEADER_LEN + records;
        if let Some(c) = comment {
            let xml = c.hd_xml();
            if xml.len() < self.hd_comment_room {
                let mut data = xml.into_bytes();
                data.resize(self.hd_comment_room, 0);
                self.out
                    .seek(SeekFrom::Start(self.hd_comment + HEADER_LEN))?;
                self.out.write_all(&data)?;
            } else {
                let mut bytes = Vec::new();
                Block::text(b"##MD", &xml, 0).encode(&mut bytes);
                self.out.seek(SeekFrom::Start(end))?;
                self.out.write_all(&bytes)?;
                self.out
                    .seek(SeekFrom::Start(link_at(ID_LEN, HD_MD_COMMENT)))?;
                self.out.write_all(&end.to_le_bytes())?;
            }
        }
        self.out.seek(SeekFrom::Start(self.dt + 8))?;
        self.out.write_all(&(HEADER_LEN + records).to_le_bytes())?;
        self.out
            .seek(SeekFrom::Start(self.cg + CG_CYCLE_COUNT_AT))?;
        self.out.write_all(&self.rows.to_le_bytes())?;
        // Only once everything else is on disk is the file marked finalized.
        self.out.flush()?;
        self.out.seek(SeekFrom::Start(0))?;
        self.out.write_all(ID_FINAL)?;
        self.out.seek(SeekFrom::Start(ID_UNFIN_FLAGS_AT))?;
        self.out.write_all(&0u16.to_le_bytes())?;
        self.out.seek(SeekFrom::End(0))?;
        self.out.flush()?;
        Ok(self.out)
    }
}
