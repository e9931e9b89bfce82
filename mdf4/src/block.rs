//! The block encoding of ASAM MDF 4.1 shared by the writer and the reader: the common
//! block header, where the fields this crate patches or reads lie, and text blocks.
//!
//! Every block but the ID block starts with the common header (spec: "Block header"):
//! `id: CHAR[4]` (`##XX`), 4 reserved bytes, `length: UINT64` (of the whole block, bytes),
//! `link_count: UINT64`, then `link_count` links (`LINK` = UINT64 file offset, 0 = NIL),
//! then the data section. All integers are little endian; every block starts at an offset
//! that is a multiple of 8 (the spec's 8-byte alignment), so each length here is rounded up.

/// Length of the ID block at offset 0 (IDBLOCK), bytes.
pub const ID_LEN: u64 = 64;
/// Length of the common block header, bytes.
pub const HEADER_LEN: u64 = 24;
/// `id_file` of a finalized file (IDBLOCK).
pub const ID_FINAL: &[u8; 8] = b"MDF     ";
/// `id_file` of an unfinalized file (IDBLOCK, "UnFinMF ": some counters still to update).
pub const ID_UNFINISHED: &[u8; 8] = b"UnFinMF ";
/// `id_vers` written: MDF 4.10.
pub const ID_VERSION: &[u8; 8] = b"4.10    ";
/// `id_ver` written (version number, 410 for 4.10).
pub const ID_VERSION_NUMBER: u16 = 410;
/// Offset of `id_ver` (UINT16) in the ID block.
pub const ID_VER_AT: u64 = 28;
/// Offset of `id_unfin_flags` (UINT16) in the ID block.
pub const ID_UNFIN_FLAGS_AT: u64 = 60;
/// `id_unfin_flags` bit 0: the cycle counters of CG blocks must be updated.
pub const UNFIN_CG_COUNTERS: u16 = 1 << 0;
/// `id_unfin_flags` bit 2: the length of the last DT block must be updated.
pub const UNFIN_DT_LENGTH: u16 = 1 << 2;

/// HDBLOCK links: `hd_dg_first`, `hd_fh_first`, `hd_ch_first`, `hd_at_first`,
/// `hd_ev_first`, `hd_md_comment`.
pub const HD_LINKS: usize = 6;
/// Index of `hd_dg_first` among the HD links.
pub const HD_DG_FIRST: usize = 0;
/// Index of `hd_fh_first` among the HD links.
pub const HD_FH_FIRST: usize = 1;
/// Index of `hd_md_comment` among the HD links.
pub const HD_MD_COMMENT: usize = 5;
/// FHBLOCK links: `fh_fh_next`, `fh_md_comment`.
pub const FH_LINKS: usize = 2;
/// DGBLOCK links: `dg_dg_next`, `dg_cg_first`, `dg_data`, `dg_md_comment`.
pub const DG_LINKS: usize = 4;
/// CGBLOCK links: `cg_cg_next`, `cg_cn_first`, `cg_tx_acq_name`, `cg_si_acq_source`,
/// `cg_sr_first`, `cg_md_comment`.
pub const CG_LINKS: usize = 6;
/// Offset of `cg_cycle_count` (UINT64) in a CG block: after the header, the six links and
/// `cg_record_id`.
pub const CG_CYCLE_COUNT_AT: u64 = HEADER_LEN + 8 * CG_LINKS as u64 + 8;
/// CNBLOCK links: `cn_cn_next`, `cn_composition`, `cn_tx_name`, `cn_si_source`,
/// `cn_cc_conversion`, `cn_data`, `cn_md_unit`, `cn_md_comment`.
pub const CN_LINKS: usize = 8;
/// `cn_type` of a fixed-length data channel.
pub const CN_TYPE_DATA: u8 = 0;
/// `cn_type` of a master channel.
pub const CN_TYPE_MASTER: u8 = 2;
/// `cn_sync_type` of a time channel (s).
pub const CN_SYNC_TIME: u8 = 1;
/// `cn_data_type` of an IEEE 754 float, little endian.
pub const CN_FLOAT_LE: u8 = 4;

/// Offset of link `index` in the block at `block`.
pub fn link_at(block: u64, index: usize) -> u64 {
    block + HEADER_LEN + 8 * index as u64
}

/// `n` rounded up to a multiple of 8.
pub fn align8(n: u64) -> u64 {
    n.div_ceil(8) * 8
}

/// A block to be written: its id, links and data section (the header is derived).
pub struct Block {
    /// `##XX`.
    pub id: [u8; 4],
    /// Links, file offsets (0 = NIL).
    pub links: Vec<u64>,
    /// Data section (padded with zeros to the 8-byte alignment when encoded).
    pub data: Vec<u8>,
}

impl Block {
    /// A block with `links` NIL links and `data`.
    pub fn new(id: &[u8; 4], links: usize, data: Vec<u8>) -> Block {
        Block {
            id: *id,
            links: vec![0; links],
            data,
        }
    }

    /// A TXBLOCK (`##TX`, plain text) or MDBLOCK (`##MD`, XML) holding `text`: UTF-8,
    /// zero-terminated, then `reserve` more zero bytes (room to rewrite the text in place).
    pub fn text(id: &[u8; 4], text: &str, reserve: usize) -> Block {
        let mut data = Vec::with_capacity(text.len() + 1 + reserve);
        data.extend_from_slice(text.as_bytes());
        data.resize(text.len() + 1 + reserve, 0);
        Block::new(id, 0, data)
    }

    /// Length of the encoded block (`length` of its header), bytes, 8-byte aligned.
    pub fn len(&self) -> u64 {
        align8(HEADER_LEN + 8 * self.links.len() as u64 + self.data.len() as u64)
    }

    /// Appends the encoded block to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        let start = out.len();
        out.extend_from_slice(&self.id);
        out.extend_from_slice(&[0; 4]);
        out.extend_from_slice(&self.len().to_le_bytes());
        out.extend_from_slice(&(self.links.len() as u64).to_le_bytes());
        for l in &self.links {
            out.extend_from_slice(&l.to_le_bytes());
        }
        out.extend_from_slice(&self.data);
        out.resize(start + self.len() as usize, 0);
    }
}

/// Little-endian field writer for data sections.
#[derive(Default)]
pub struct Fields(pub Vec<u8>);

impl Fields {
    /// Appends a UINT8.
    pub fn u8(mut self, v: u8) -> Self {
        self.0.push(v);
        self
    }
    /// Appends a UINT16.
    pub fn u16(mut self, v: u16) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends a UINT32.
    pub fn u32(mut self, v: u32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends a UINT64.
    pub fn u64(mut self, v: u64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends a REAL (f64).
    pub fn f64(mut self, v: f64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends `n` zero bytes (reserved fields).
    pub fn zeros(mut self, n: usize) -> Self {
        self.0.resize(self.0.len() + n, 0);
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_aligned_and_carry_their_length() {
        let b = Block::text(b"##TX", "rad/s", 0);
        // 24 header + 6 bytes of text with its terminator, rounded up to 32.
        assert_eq!(b.len(), 32);
        let mut out = Vec::new();
        b.encode(&mut out);
        assert_eq!(out.len(), 32);
        assert_eq!(&out[..4], b"##TX");
        assert_eq!(u64::from_le_bytes(out[8..16].try_into().unwrap()), 32);
        assert_eq!(u64::from_le_bytes(out[16..24].try_into().unwrap()), 0);
        assert_eq!(&out[24..30], b"rad/s\0");
        assert!(out[30..].iter().all(|&b| b == 0));
        let cg = Block::new(b"##CG", CG_LINKS, Fields::default().zeros(32).0);
        assert_eq!(cg.len(), 104, "CGBLOCK is 104 bytes in MDF 4.1");
    }
}
