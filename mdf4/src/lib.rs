//! ASAM MDF 4 traces for hil: the few blocks of MDF 4.10 a trace needs, written as a stream
//! while a run goes ([`Writer`]), and a reader of MDF 4.x files into f64 columns
//! ([`read`]).
//!
//! A hil trace is one data group with one channel group: one record per cycle, every
//! channel a little-endian f64, the master channel `t` (s) marked as the time master, each
//! channel with its SI unit and comment, the graph and the run summary in the file comment
//! (HD block), the tool in the file history (FH block). The spec's names of the blocks and
//! fields are used throughout (ASAM MDF 4.1: IDBLOCK, HDBLOCK, FHBLOCK, MDBLOCK, TXBLOCK,
//! DGBLOCK, CGBLOCK, CNBLOCK, DTBLOCK).
//!
//! ```no_run
//! let table = hil_mdf4::read("trace.mf4")?;
//! for c in &table.columns {
//!     println!("{} [{}]: {} values", c.name, c.unit, c.values.len());
//! }
//! # Ok::<(), hil_mdf4::Error>(())
//! ```

mod block;
mod comment;
mod error;
mod reader;
mod writer;

pub use comment::{Comment, Tool};
pub use error::Error;
pub use reader::{Column, Table, is_mdf, read, read_groups};
pub use writer::{Channel, Layout, Writer};

/// Creates the file at `path` (replacing it) and writes the blocks of `layout`: a buffered
/// [`Writer`] on it.
pub fn create(
    path: impl AsRef<std::path::Path>,
    layout: &Layout,
) -> std::io::Result<Writer<std::io::BufWriter<std::fs::File>>> {
    let file = std::fs::File::create(path)?;
    Writer::new(std::io::BufWriter::with_capacity(1 << 16, file), layout)
}
