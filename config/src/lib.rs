//! Configuration files of hil: RON reading with `file:line:column` errors, field
//! validation, positions in RON text and path resolution. Shared by every crate that reads
//! a graph or a parameter file; knows nothing of the rig or the runtime.
//!
//! - [`error`]: [`ParamError`] and [`FieldError`];
//! - [`fragment`]: RON text embedded in a file, parsed with positions in that file;
//! - [`read`]: parsing and loading RON files;
//! - [`validate`]: the [`Validate`] trait and range checks;
//! - [`locate`]: byte offsets and field paths → line and column;
//! - [`path`]: relative paths against a file's folder.

pub mod error;
pub mod fragment;
pub mod locate;
pub mod path;
pub mod read;
pub mod validate;

pub use error::{FieldError, ParamError};
pub use fragment::Fragment;
pub use locate::{Locator, line_col, locate};
pub use path::resolve;
pub use read::{
    from_ron_error, load_ron, load_validated, no_duplicate_keys, parse_ron, parse_validated,
    read_source, ron_options,
};
pub use validate::{Validate, finite, fmt_num, non_negative, positive};
