//! # parta-policy
//!
//! The step loop of the part-aware opener (paper §3.2): wait for a fresh
//! `perception/affordance` result, act on the best-scoring part's best point with its
//! primitive (pull or push) through `motion/goal`, judge progress from perception alone, and
//! repeat until the tracked door or drawer is open far enough or the step budget is spent.
//!
//! - [`settings`]: [`PolicySettings`], every key with its default;
//! - [`choice`]: which part, point, primitive and direction;
//! - [`geometry`]: gripper frames (the conventions data collection recorded with) and the
//!   waypoints of each primitive;
//! - [`opening`]: how the acted part opens (articulation, front, likely hinge), from one
//!   observation;
//! - [`hook`]: closed fingers behind the free edge of a door or drawer with no handle;
//! - [`progress`]: tracking and re-identifying the acted door or drawer, progress from poses;
//! - [`deadline`]: stage deadlines with an injectable clock and the retry/abort reaction;
//! - [`summary`]: the episode summary (text block, JSON);
//! - [`episode`]: the step loop of one episode over a [`episode::Link`] (the process's, or
//!   `parta eval`'s in-process one);
//! - [`node`]: the process's link over the runtime.
//!
//! The process exits 0 when the episode succeeds and 3 when it failed or was aborted
//! ([`summary::Outcome::exit_code`]).

#![warn(missing_docs)]

pub mod choice;
pub mod deadline;
pub mod episode;
pub mod geometry;
pub mod hook;
pub mod node;
pub mod opening;
pub mod progress;
pub mod settings;
pub mod summary;

pub use settings::{CandidateOrder, DeadlineReaction, PolicySettings, SettingsError};
pub use summary::{EpisodeSummary, Outcome};
