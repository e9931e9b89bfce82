//! Test campaigns (`hil campaign CAMPAIGN.ron`): which candidate part suits the system under
//! test, answered in one command. Each candidate load replaces one LoadModel node of a
//! graph; each is run (in lockstep, or hot-swapped on the running rig), scored with the
//! campaign's criteria over its trace, checked against the constraints, ranked and reported.
//!
//! - [`spec`]: the campaign file, checked before anything runs (`file:line:column`);
//! - [`criteria`]: the criteria, pure functions over trace columns;
//! - [`lockstep`]: one deterministic in-process run per candidate, on several threads;
//! - [`realtime`]: one run on the wall clock, the node hot-swapped to each candidate;
//! - [`report`]: rows, ranking, `summary.json`/`.csv`, `report.html`, `overlays.png`;
//! - [`shard`]: `--shard I/N` and merging the shards' partial summaries.

pub mod criteria;
pub mod lockstep;
pub mod realtime;
pub mod report;
pub mod shard;
pub mod spec;

pub use report::{Row, Status, Summary};
pub use shard::Shard;
pub use spec::Campaign;
