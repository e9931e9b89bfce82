//! Reading MDF 4.x files into tables of f64 columns: what `hil compare` and `hil plot` need.
//!
//! Reads sorted files (one channel group with records per data group), records in DT
//! blocks directly or through DL lists (and an HL list), channels of the integer and float
//! data types with identity, linear or rational conversions, and invalidation bits (an
//! invalid value reads NaN). Other channels (strings, byte arrays, text conversions…) are
//! skipped and listed in [`Table::skipped`]. Compressed data (DZ) and the column-oriented
//! blocks of MDF 4.2 are refused with a message saying how to convert the file.
//!
//! A file still marked unfinalized (`UnFinMF `, a run that was killed or is still going)
//! is read as far as its records go: the rows are counted from the file's length, an
//! incomplete last row is dropped, and [`Table::unfinished`] says so.

use crate::block::*;
use crate::comment::{Comment, plain};
use crate::error::Error;
use std::collections::HashSet;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// One channel: its name, unit, comment and every value as f64.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// Channel name.
    pub name: String,
    /// Unit (empty: none given, e.g. a count or a flag).
    pub unit: String,
    /// Channel comment (empty: none).
    pub comment: String,
    /// Physical values, one per record (NaN where the record marks it invalid).
    pub values: Vec<f64>,
}

/// One channel group of a file: its channels as columns of equal length.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// The file.
    pub path: PathBuf,
    /// `id_prog` of the ID block: the program that wrote the file (e.g. `hil`).
    pub program: String,
    /// The file comment (HD block).
    pub comment: Comment,
    /// Name of the channel group (empty: none).
    pub group: String,
    /// Comment of the channel group (empty: none).
    pub group_comment: String,
    /// The channels read, in record order.
    pub columns: Vec<Column>,
    /// Index in `columns` of the master channel (time), if there is one.
    pub master: Option<usize>,
    /// Channels not read, each with the reason.
    pub skipped: Vec<String>,
    /// `Some(what)` when the file was not finalized: how its rows were found.
    pub unfinished: Option<String>,
}

impl Table {
    /// Number of rows (records).
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, |c| c.values.len())
    }

    /// The column named `name`.
    pub fn column(&self, name: &str) -> Option<&Column> {
        self.columns.iter().find(|c| c.name == name)
    }
}

/// Whether the file at `path` starts like an MDF 4 file (finalized or not).
pub fn is_mdf(path: impl AsRef<Path>) -> bool {
    let mut head = [0u8; 8];
    File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok()
        && (&head == ID_FINAL || &head == ID_UNFINISHED)
}

/// Reads a file with exactly one channel group that has channels (a hil trace, or any
/// sorted MDF 4 file of one group).
pub fn read(path: impl AsRef<Path>) -> Result<Table, Error> {
    let path = path.as_ref();
    let mut groups = read_groups(path)?;
    match groups.len() {
        1 => Ok(groups.remove(0)),
        0 => Err(Error {
            path: path.to_path_buf(),
            offset: None,
            message: "the file has no channel group with channels; give a trace written by `hil run --trace FILE.mf4`".into(),
        }),
        n => Err(Error {
            path: path.to_path_buf(),
            offset: None,
            message: format!(
                "the file has {n} channel groups ({}); hil reads files of one group: save the group you need on its own (asammdf: `MDF(file).filter([...]).save(new)`)",
                groups
                    .iter()
                    .map(|g| format!("`{}`", g.group))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }),
    }
}

/// Reads every channel group that has channels, in file order.
pub fn read_groups(path: impl AsRef<Path>) -> Result<Vec<Table>, Error> {
    let path = path.as_ref();
    let mut src = Source::open(path)?;
    let id = src.identification()?;
    let hd = src.block(ID_LEN, &[b"##HD"], "HD (header)", HD_LINKS, 0)?;
    let comment = Comment::parse(&src.text(hd.links[HD_MD_COMMENT])?);
    let mut tables = Vec::new();
    let mut seen = HashSet::new();
    let mut dg_at = hd.links[HD_DG_FIRST];
    while dg_at != 0 {
        src.visit(&mut seen, dg_at)?;
        let dg = src.block(dg_at, &[b"##DG"], "DG (data group)", DG_LINKS, 1)?;
        let rec_id = dg.data[0] as u64;
        let mut groups = Vec::new();
        let mut cg_at = dg.links[1];
        while cg_at != 0 {
            src.visit(&mut seen, cg_at)?;
            let cg = src.block(cg_at, &[b"##CG"], "CG (channel group)", CG_LINKS, 32)?;
            // cg_flags bit 0: a VLSD group holds variable-length signal data, no records.
            cg_at = cg.links[0];
            if u16_at(&cg.data, 16) & 1 == 0 {
                groups.push(cg);
            }
        }
        if groups.len() > 1 {
            return Err(src.err(
                Some(dg_at),
                format!(
                    "the data group holds {} channel groups whose records are mixed (an unsorted file); sort it first (asammdf: `MDF(file).save(new)` writes sorted files)",
                    groups.len()
                ),
            ));
        }
        if let Some(cg) = groups.pop() {
            let table = src.group(&id, &comment, rec_id, &cg, dg.links[2])?;
            if !table.columns.is_empty() {
                tables.push(table);
            }
        }
        dg_at = dg.links[0];
    }
    Ok(tables)
}

/// What the ID block says.
struct Identification {
    program: String,
    /// Marked unfinalized (`UnFinMF `), with its `id_unfin_flags`.
    unfinished: Option<u16>,
}

/// A block as read: id, links and data section.
struct Raw {
    at: u64,
    links: Vec<u64>,
    data: Vec<u8>,
}

/// Where a channel's value lies in a record and how it is decoded.
struct Decoder {
    column: usize,
    kind: Kind,
    conversion: Conversion,
    /// Bit position of its invalidation bit in the record's invalidation bytes.
    invalid_bit: Option<u32>,
    all_invalid: bool,
}

enum Kind {
    /// Little-endian f64 at this byte offset (what hil writes).
    F64Le(usize),
    Float {
        at: usize,
        big: bool,
        bits: u32,
    },
    Int {
        at: usize,
        bit: u32,
        bits: u32,
        signed: bool,
        big: bool,
    },
    /// Virtual channel: the value is the record index.
    Index,
}

enum Conversion {
    Identity,
    Linear(f64, f64),
    Rational([f64; 6]),
}

impl Conversion {
    fn apply(&self, x: f64) -> f64 {
        match self {
            Conversion::Identity => x,
            Conversion::Linear(a, b) => a + b * x,
            Conversion::Rational(p) => {
                (p[0] * x * x + p[1] * x + p[2]) / (p[3] * x * x + p[4] * x + p[5])
            }
        }
    }
}

/// A stretch of records in a data block: file offset and length.
struct Extent {
    at: u64,
    len: u64,
}

struct Source {
    file: File,
    len: u64,
    path: PathBuf,
}

fn u16_at(d: &[u8], at: usize) -> u16 {
    u16::from_le_bytes(d[at..at + 2].try_into().expect("length checked"))
}
fn u32_at(d: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(d[at..at + 4].try_into().expect("length checked"))
}
fn u64_at(d: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(d[at..at + 8].try_into().expect("length checked"))
}
fn f64_at(d: &[u8], at: usize) -> f64 {
    f64::from_bits(u64_at(d, at))
}

/// Largest metadata block read (a TX/MD/CN… block longer than this is damage).
const MAX_META_BLOCK: u64 = 64 << 20;

/// Bytes read from data blocks at a time.
const CHUNK: usize = 1 << 20;

impl Source {
    fn open(path: &Path) -> Result<Source, Error> {
        let fail = |message: String| Error {
            path: path.to_path_buf(),
            offset: None,
            message,
        };
        let file = File::open(path).map_err(|e| {
            fail(format!(
                "cannot open the trace ({e}); give the path of an .mf4 file written by `hil run --trace FILE.mf4`"
            ))
        })?;
        let len = file
            .metadata()
            .map_err(|e| fail(format!("cannot read the file's length ({e})")))?
            .len();
        Ok(Source {
            file,
            len,
            path: path.to_path_buf(),
        })
    }

    fn err(&self, offset: Option<u64>, message: String) -> Error {
        Error {
            path: self.path.clone(),
            offset,
            message,
        }
    }

    fn read_at(&mut self, at: u64, n: u64, what: &str) -> Result<Vec<u8>, Error> {
        if at.checked_add(n).is_none_or(|end| end > self.len) {
            return Err(self.err(
                Some(at),
                format!(
                    "the {what} needs {n} bytes here, but the file ends at byte {}: the file is truncated (copied while being written, or cut short)",
                    self.len
                ),
            ));
        }
        let mut buf = vec![0; n as usize];
        self.file
            .seek(SeekFrom::Start(at))
            .and_then(|_| self.file.read_exact(&mut buf))
            .map_err(|e| self.err(Some(at), format!("cannot read the {what} ({e})")))?;
        Ok(buf)
    }

    fn identification(&mut self) -> Result<Identification, Error> {
        let head_len = self.len.min(ID_LEN);
        let head = self.read_at(0, head_len, "ID block")?;
        let magic_ok = head.len() >= 8 && (&head[..8] == ID_FINAL || &head[..8] == ID_UNFINISHED);
        if !magic_ok {
            return Err(self.err(None, not_mdf(&head)));
        }
        if head.len() < ID_LEN as usize {
            return Err(self.err(
                Some(0),
                format!(
                    "the file has {} bytes, fewer than the 64 of the ID block every MDF file starts with: it is truncated",
                    head.len()
                ),
            ));
        }
        let version = String::from_utf8_lossy(&head[8..16])
            .trim_matches(|c: char| c == ' ' || c == '\0')
            .to_string();
        let number = u16_at(&head, ID_VER_AT as usize);
        if !version.starts_with("4.") || !(400..500).contains(&number) {
            return Err(self.err(
                Some(8),
                format!(
                    "this is an MDF {version} file (version number {number}); hil reads MDF 4.x: convert it (asammdf: `MDF(file).convert('4.10').save(new)`)"
                ),
            ));
        }
        let program = String::from_utf8_lossy(&head[16..24])
            .trim_matches(|c: char| c == ' ' || c == '\0')
            .to_string();
        let unfinished =
            (&head[..8] == ID_UNFINISHED).then(|| u16_at(&head, ID_UNFIN_FLAGS_AT as usize));
        Ok(Identification {
            program,
            unfinished,
        })
    }

    fn visit(&self, seen: &mut HashSet<u64>, at: u64) -> Result<(), Error> {
        if seen.insert(at) {
            Ok(())
        } else {
            Err(self.err(
                Some(at),
                "a chain of blocks links back to this block (a loop): the file is damaged".into(),
            ))
        }
    }

    /// The common header at `at`: (id, length, link count), checked against `expect`.
    fn header(
        &mut self,
        at: u64,
        expect: &[&[u8; 4]],
        what: &str,
    ) -> Result<([u8; 4], u64, u64), Error> {
        let h = self.read_at(at, HEADER_LEN, &format!("{what} block"))?;
        let id: [u8; 4] = h[..4].try_into().expect("4 bytes");
        if !expect.contains(&&id) {
            let wanted: Vec<String> = expect
                .iter()
                .map(|e| String::from_utf8_lossy(&e[..]).into_owned())
                .collect();
            return Err(self.err(
                Some(at),
                format!(
                    "expected a {what} block ({}) here, found {:?}: a link points to the wrong place, the file is damaged",
                    wanted.join(" or "),
                    String::from_utf8_lossy(&id)
                ),
            ));
        }
        let len = u64_at(&h, 8);
        let links = u64_at(&h, 16);
        if len < HEADER_LEN {
            return Err(self.err(
                Some(at),
                format!("the {what} block says it is {len} bytes long, shorter than its {HEADER_LEN}-byte header: the file is damaged"),
            ));
        }
        if links > (len - HEADER_LEN) / 8 {
            return Err(self.err(
                Some(at),
                format!("the {what} block has {links} links but is only {len} bytes long: the file is damaged"),
            ));
        }
        Ok((id, len, links))
    }

    /// The whole block at `at`, with at least `links` links and `data` bytes of data.
    fn block(
        &mut self,
        at: u64,
        expect: &[&[u8; 4]],
        what: &str,
        links: usize,
        data: usize,
    ) -> Result<Raw, Error> {
        let (_, len, n) = self.header(at, expect, what)?;
        if len > MAX_META_BLOCK {
            return Err(self.err(
                Some(at),
                format!("the {what} block claims {len} bytes: the file is damaged"),
            ));
        }
        let body = self.read_at(at + HEADER_LEN, len - HEADER_LEN, &format!("{what} block"))?;
        let (l, d) = body.split_at(8 * n as usize);
        if (n as usize) < links || d.len() < data {
            return Err(self.err(
                Some(at),
                format!(
                    "the {what} block has {n} links and {} data bytes; MDF 4.1 gives it at least {links} and {data}: the file is damaged",
                    d.len()
                ),
            ));
        }
        Ok(Raw {
            at,
            links: l.chunks_exact(8).map(|c| u64_at(c, 0)).collect(),
            data: d.to_vec(),
        })
    }

    /// The text of the TX or MD block at `at` (empty for NIL).
    fn text(&mut self, at: u64) -> Result<String, Error> {
        if at == 0 {
            return Ok(String::new());
        }
        let b = self.block(at, &[b"##TX", b"##MD"], "TX/MD (text)", 0, 0)?;
        let end = b.data.iter().position(|&c| c == 0).unwrap_or(b.data.len());
        Ok(String::from_utf8_lossy(&b.data[..end]).into_owned())
    }

    fn group(
        &mut self,
        id: &Identification,
        comment: &Comment,
        rec_id: u64,
        cg: &Raw,
        data_link: u64,
    ) -> Result<Table, Error> {
        let group = plain(&self.text(cg.links[2])?);
        let group_comment = plain(&self.text(cg.links[5])?);
        let cycle_count = u64_at(&cg.data, 8);
        let data_bytes = u32_at(&cg.data, 24) as u64;
        let inval_bytes = u32_at(&cg.data, 28) as u64;
        let record = rec_id + data_bytes + inval_bytes;
        let mut columns = Vec::new();
        let mut decoders = Vec::new();
        let mut skipped = Vec::new();
        let mut master = None;
        let mut seen = HashSet::new();
        let mut cn_at = cg.links[1];
        while cn_at != 0 {
            self.visit(&mut seen, cn_at)?;
            let cn = self.block(cn_at, &[b"##CN"], "CN (channel)", CN_LINKS, 72)?;
            cn_at = cn.links[0];
            let name = plain(&self.text(cn.links[2])?);
            let mut unit = plain(&self.text(cn.links[6])?);
            let comment = plain(&self.text(cn.links[7])?);
            let (conversion, cc_unit) = match self.conversion(cn.links[4], &name)? {
                Ok(c) => c,
                Err(why) => {
                    skipped.push(format!("{name} ({why})"));
                    continue;
                }
            };
            if unit.is_empty() {
                unit = cc_unit;
            }
            let kind = match channel_kind(&cn, data_bytes) {
                Ok(k) => k,
                Err(Some(why)) => {
                    skipped.push(format!("{name} ({why})"));
                    continue;
                }
                Err(None) => {
                    return Err(self.err(
                        Some(cn.at),
                        format!(
                            "channel `{name}` lies outside the {data_bytes}-byte record of its group: the file is damaged"
                        ),
                    ));
                }
            };
            let flags = u32_at(&cn.data, 12);
            // cn_flags bit 1: invalidation bit valid (cn_inval_bit_pos); bit 0: all invalid.
            let invalid_bit = (flags & 2 != 0 && inval_bytes > 0).then(|| u32_at(&cn.data, 16));
            if let Some(bit) = invalid_bit
                && u64::from(bit) >= 8 * inval_bytes
            {
                return Err(self.err(
                    Some(cn.at),
                    format!("channel `{name}`'s invalidation bit {bit} lies outside the {inval_bytes} invalidation bytes: the file is damaged"),
                ));
            }
            if cn.data[0] == CN_TYPE_MASTER || cn.data[0] == 3 {
                master.get_or_insert(columns.len());
            }
            decoders.push(Decoder {
                column: columns.len(),
                kind,
                conversion,
                invalid_bit,
                all_invalid: flags & 1 != 0,
            });
            columns.push(Column {
                name,
                unit,
                comment,
                values: Vec::new(),
            });
        }

        let last_grows = id.unfinished.is_some_and(|f| f & UNFIN_DT_LENGTH != 0);
        let extents = self.extents(data_link, last_grows)?;
        let available: u64 = extents.iter().map(|e| e.len).sum();
        let mut unfinished = None;
        let rows = if record == 0 {
            0
        } else if let Some(flags) = id.unfinished {
            let whole = available / record;
            let rest = available % record;
            let rows = if flags & UNFIN_CG_COUNTERS != 0 {
                whole
            } else {
                whole.min(cycle_count)
            };
            unfinished = Some(format!(
                "the file was not finalized (its run was killed, or is still going): {rows} rows read as far as the records go{}",
                if rest > 0 {
                    format!(", {rest} bytes of an incomplete last row ignored")
                } else {
                    String::new()
                }
            ));
            rows
        } else {
            if cycle_count
                .checked_mul(record)
                .is_none_or(|bytes| available < bytes)
            {
                return Err(self.err(
                    Some(cg.at),
                    format!(
                        "channel group `{group}` counts {cycle_count} records of {record} bytes, but its data blocks hold {available} bytes: the file is truncated or damaged"
                    ),
                ));
            }
            cycle_count
        };
        for c in &mut columns {
            c.values.reserve_exact(rows as usize);
        }
        self.decode(
            &extents,
            rows,
            rec_id as usize,
            data_bytes as usize,
            record as usize,
            &decoders,
            &mut columns,
        )?;
        Ok(Table {
            path: self.path.clone(),
            program: id.program.clone(),
            comment: comment.clone(),
            group,
            group_comment,
            columns,
            master,
            skipped,
            unfinished,
        })
    }

    /// The conversion at `at` (NIL: identity) and its unit; `Err` (inner) when this reader
    /// does not apply that conversion type.
    #[allow(clippy::type_complexity)]
    fn conversion(
        &mut self,
        at: u64,
        name: &str,
    ) -> Result<Result<(Conversion, String), String>, Error> {
        if at == 0 {
            return Ok(Ok((Conversion::Identity, String::new())));
        }
        // CCBLOCK links: cc_tx_name, cc_md_unit, cc_md_comment, cc_cc_inverse, cc_ref…;
        // data: cc_type, cc_precision, cc_flags, cc_ref_count, cc_val_count,
        // cc_phy_range_min, cc_phy_range_max, cc_val[cc_val_count].
        let cc = self.block(at, &[b"##CC"], "CC (conversion)", 4, 24)?;
        let unit = plain(&self.text(cc.links[1])?);
        let kind = cc.data[0];
        let count = u16_at(&cc.data, 6) as usize;
        let vals: Vec<f64> = (0..count)
            .filter(|i| 24 + 8 * i + 8 <= cc.data.len())
            .map(|i| f64_at(&cc.data, 24 + 8 * i))
            .collect();
        let need = match kind {
            0 => 0,
            1 => 2,
            2 => 6,
            _ => {
                return Ok(Err(format!(
                    "conversion type {kind}: hil reads identity (0), linear (1) and rational (2) conversions"
                )));
            }
        };
        if vals.len() < need {
            return Err(self.err(
                Some(at),
                format!("the conversion of channel `{name}` has {} values, its type {kind} needs {need}: the file is damaged", vals.len()),
            ));
        }
        let c = match kind {
            0 => Conversion::Identity,
            1 => Conversion::Linear(vals[0], vals[1]),
            _ => Conversion::Rational(vals[..6].try_into().expect("6 values")),
        };
        Ok(Ok((c, unit)))
    }

    /// The data blocks of a group, in order. `last_grows`: the last DT block's length is
    /// not written yet (unfinalized file): it runs to the end of the file.
    fn extents(&mut self, at: u64, last_grows: bool) -> Result<Vec<Extent>, Error> {
        let mut dts = Vec::new();
        if at != 0 {
            let (id, _, _) = self.header(
                at,
                &[b"##DT", b"##DL", b"##HL", b"##DZ", b"##DV", b"##DI"],
                "data",
            )?;
            match &id {
                b"##DT" => dts.push(at),
                b"##DL" => self.data_list(at, &mut dts)?,
                b"##HL" => {
                    let hl = self.block(at, &[b"##HL"], "HL (header list)", 1, 0)?;
                    self.data_list(hl.links[0], &mut dts)?;
                }
                b"##DZ" => return Err(self.compressed(at)),
                _ => {
                    return Err(self.err(
                        Some(at),
                        "the records are in column-oriented MDF 4.2 blocks (DV/DI); hil reads row-oriented files: convert it (asammdf: `MDF(file).convert('4.10').save(new)`)".into(),
                    ));
                }
            }
        }
        let mut out = Vec::with_capacity(dts.len());
        let n = dts.len();
        for (i, dt) in dts.into_iter().enumerate() {
            let (id, len, _) = self.header(dt, &[b"##DT", b"##DZ"], "DT (data)")?;
            if &id == b"##DZ" {
                return Err(self.compressed(dt));
            }
            let start = dt + HEADER_LEN;
            let len = if i + 1 == n && last_grows {
                self.len.saturating_sub(start)
            } else {
                let data = len.saturating_sub(HEADER_LEN);
                if start + data > self.len {
                    return Err(self.err(
                        Some(dt),
                        format!(
                            "the DT block holds {data} bytes of records, but the file ends {} bytes after its start: the file is truncated",
                            self.len - start
                        ),
                    ));
                }
                data
            };
            out.push(Extent { at: start, len });
        }
        Ok(out)
    }

    fn compressed(&self, at: u64) -> Error {
        self.err(
            Some(at),
            "the records are compressed (DZ blocks); hil reads uncompressed files: save it without compression (asammdf: `MDF(file).save(new, compression=0)`)".into(),
        )
    }

    fn data_list(&mut self, mut at: u64, dts: &mut Vec<u64>) -> Result<(), Error> {
        let mut seen = HashSet::new();
        while at != 0 {
            self.visit(&mut seen, at)?;
            let dl = self.block(at, &[b"##DL"], "DL (data list)", 1, 0)?;
            dts.extend(dl.links[1..].iter().copied().filter(|&l| l != 0));
            at = dl.links[0];
        }
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn decode(
        &mut self,
        extents: &[Extent],
        rows: u64,
        rec_id: usize,
        data_bytes: usize,
        record: usize,
        decoders: &[Decoder],
        columns: &mut [Column],
    ) -> Result<(), Error> {
        let mut left = rows as usize;
        let mut carry: Vec<u8> = Vec::new();
        let mut index = 0u64;
        let per_chunk = (CHUNK / record.max(1)).max(1) * record.max(1);
        for e in extents {
            let mut at = e.at;
            let end = e.at + e.len;
            while at < end && left > 0 {
                let want = ((left * record).saturating_sub(carry.len()))
                    .min(per_chunk)
                    .min((end - at) as usize);
                let mut buf = std::mem::take(&mut carry);
                buf.extend_from_slice(&self.read_at(at, want as u64, "DT (data) block")?);
                at += want as u64;
                let whole = (buf.len() / record).min(left);
                for r in buf[..whole * record].chunks_exact(record) {
                    let data = &r[rec_id..rec_id + data_bytes];
                    let inval = &r[rec_id + data_bytes..];
                    for d in decoders {
                        columns[d.column].values.push(d.value(data, inval, index));
                    }
                    index += 1;
                }
                left -= whole;
                carry = buf[whole * record..].to_vec();
            }
        }
        Ok(())
    }
}

impl Decoder {
    fn value(&self, data: &[u8], inval: &[u8], index: u64) -> f64 {
        if self.all_invalid
            || self
                .invalid_bit
                .is_some_and(|b| inval[(b / 8) as usize] >> (b % 8) & 1 == 1)
        {
            return f64::NAN;
        }
        let raw = match self.kind {
            Kind::F64Le(at) => f64_at(data, at),
            Kind::Float { at, big, bits } => {
                let mut b = [0u8; 8];
                let n = (bits / 8) as usize;
                b[..n].copy_from_slice(&data[at..at + n]);
                if big {
                    b[..n].reverse();
                }
                if bits == 32 {
                    f32::from_le_bytes(b[..4].try_into().expect("4")) as f64
                } else {
                    f64::from_le_bytes(b)
                }
            }
            Kind::Int {
                at,
                bit,
                bits,
                signed,
                big,
            } => {
                let n = (bit + bits).div_ceil(8) as usize;
                let mut b = [0u8; 16];
                b[..n].copy_from_slice(&data[at..at + n]);
                if big {
                    b[..n].reverse();
                }
                let word = u128::from_le_bytes(b) >> bit;
                let mask = if bits >= 128 {
                    u128::MAX
                } else {
                    (1u128 << bits) - 1
                };
                let v = (word & mask) as u64;
                if signed && bits < 64 && (v >> (bits - 1)) & 1 == 1 {
                    (v | !((1u64 << bits) - 1)) as i64 as f64
                } else if signed {
                    v as i64 as f64
                } else {
                    v as f64
                }
            }
            Kind::Index => index as f64,
        };
        self.conversion.apply(raw)
    }
}

/// How the channel `cn` is read from records of `data_bytes` bytes: `Err(Some(why))` to
/// skip it, `Err(None)` when it lies outside the record.
fn channel_kind(cn: &Raw, data_bytes: u64) -> Result<Kind, Option<String>> {
    let d = &cn.data;
    let (cn_type, data_type, bit) = (d[0], d[2], d[3] as u32);
    let at = u32_at(d, 4) as u64;
    let bits = u32_at(d, 8);
    match cn_type {
        // Virtual master or virtual data channel: the record index, converted.
        3 | 6 => return Ok(Kind::Index),
        0 | 2 | 5 => {}
        1 => return Err(Some("variable-length signal data".into())),
        _ => return Err(Some(format!("channel type {cn_type}"))),
    }
    let bytes = u64::from(bit + bits).div_ceil(8);
    if at + bytes > data_bytes {
        return Err(None);
    }
    let at = at as usize;
    match data_type {
        4 | 5 if bit == 0 && (bits == 32 || bits == 64) => Ok(if data_type == 4 && bits == 64 {
            Kind::F64Le(at)
        } else {
            Kind::Float {
                at,
                big: data_type == 5,
                bits,
            }
        }),
        4 | 5 => Err(Some(format!("a {bits}-bit float"))),
        0..=3 if (1..=64).contains(&bits) && bit < 8 => Ok(Kind::Int {
            at,
            bit,
            bits,
            signed: data_type >= 2,
            big: data_type % 2 == 1,
        }),
        0..=3 => Err(Some(format!("a {bits}-bit integer"))),
        t => Err(Some(format!(
            "data type {t}: hil reads integer and float channels"
        ))),
    }
}

/// Why a file that does not start with `MDF     ` or `UnFinMF ` is not read.
fn not_mdf(head: &[u8]) -> String {
    if head.is_empty() {
        return "the file is empty; give an .mf4 file written by `hil run --trace FILE.mf4`".into();
    }
    let text = std::str::from_utf8(head).ok().filter(|t| {
        t.chars()
            .all(|c| !c.is_control() || c == '\n' || c == '\r' || c == '\t')
    });
    match text {
        Some(t) => {
            let first = t.lines().next().unwrap_or("");
            let shown: String = first.chars().take(40).collect();
            if first.contains(',') || first.starts_with('#') {
                format!(
                    "this is not an MDF 4 file but text starting `{shown}…`, which looks like a CSV trace: read it as CSV (name it .csv), or give an .mf4 file written by `hil run --trace FILE.mf4`"
                )
            } else {
                format!(
                    "this is not an MDF 4 file but text starting `{shown}…`; an MDF 4 file starts with `MDF     ` or `UnFinMF `: give an .mf4 file written by `hil run --trace FILE.mf4`"
                )
            }
        }
        None => format!(
            "this is not an MDF 4 file: it starts with bytes {:02x?}, not `MDF     ` or `UnFinMF `; give an .mf4 file written by `hil run --trace FILE.mf4`",
            &head[..head.len().min(8)]
        ),
    }
}
