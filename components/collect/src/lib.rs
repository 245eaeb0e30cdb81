//! # parta-collect: trial-and-error interaction data (paper §3.3) on rapier3d
//!
//! For each scene (a train-split object with its generated joint state, a sampled camera), the
//! crate renders and senses the scene with the sim's camera and the sensor process's code
//! ([`scene`]), samples points on movable parts, and for each point tries `D` directions
//! ([`directions`]) of two primitives, **pull** and **push** ([`trial`]), each in a fresh
//! world driven by the graph's motion generator. The outcomes become labels ([`labels`]):
//! per-point success ratio and best direction, per-part truncated-mean score, plus
//! segmentation, NPCS and pose ground truth. Runs use every core, are deterministic for a seed
//! and resumable ([`mod@collect`]); data go to safetensors shards with a JSON manifest ([`shard`],
//! [`collect::Manifest`]). [`stats`], [`views`], [`show`] and [`mod@bench`] read, draw and time
//! datasets; [`cli`] holds the `parta collect | dataset | bench collect` entry points.
//!
//! The success criterion is one function, [`trial::is_success`]; its definition is in the
//! [`trial`] module docs.
//!
//! ```no_run
//! use parta_collect::{CollectConfig, Preset, RunOptions, collect};
//! let config = CollectConfig::preset(Preset::Tiny);
//! let summary = collect(std::path::Path::new("/tmp/tiny-dataset"), &config, &RunOptions::default())?;
//! assert!(summary.complete);
//! # Ok::<(), parta_collect::CollectError>(())
//! ```

#![warn(missing_docs)]

pub mod bench;
pub mod cli;
pub mod collect;
pub mod directions;
pub mod error;
pub mod expert;
pub mod labels;
pub mod scene;
pub mod shard;
pub mod show;
pub mod stats;
pub mod trial;
pub mod views;

pub use collect::{
    CollectConfig, CollectSummary, DATASET_SCHEMA_VERSION, Manifest, Preset, RunOptions,
    ShardEntry, collect,
};
pub use error::{CollectError, Result};
pub use shard::Shard;
pub use trial::{
    Observation, Primitive, SuccessCriteria, TrialConfig, TrialOutcome, TrialSpec, TrialStatus,
    is_success, run_trial,
};
