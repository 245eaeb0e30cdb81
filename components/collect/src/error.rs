//! Typed errors of the crate.

use std::path::PathBuf;

/// Everything that can go wrong while collecting or reading a dataset.
///
/// File errors name the file and, for a corrupt or mismatched manifest or shard, the field.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// A configuration value is out of range.
    #[error("invalid collect config: field `{field}`: {reason}")]
    Config {
        /// The offending field, e.g. `directions` or `trial.pull_distance`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Building a scene or a trial world failed.
    #[error("scene {scene}: {source}")]
    World {
        /// Index of the scene.
        scene: usize,
        /// The world's error.
        #[source]
        source: parta_world::WorldError,
    },
    /// The sim settings of a scene were refused.
    #[error("scene {scene}: {source}")]
    Sim {
        /// Index of the scene.
        scene: usize,
        /// The sim's error.
        #[source]
        source: parta_sim::SimError,
    },
    /// The sensor refused its config or a frame.
    #[error("sensor: {0}")]
    Sensor(String),
    /// The motion generator refused its config or a start pose.
    #[error("trajectory: {0}")]
    Trajectory(String),
    /// A file could not be read or written.
    #[error("i/o error on `{path}`: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A manifest or shard is corrupt, or does not match what it should hold.
    #[error("`{path}`: field `{field}`: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// The field (manifest key path or tensor name).
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A dataset directory already holds a manifest written with other parameters.
    #[error(
        "`{path}` was written with other parameters (field `{field}`: {existing} here, {requested} \
         requested); use another directory or the same parameters to resume"
    )]
    Mismatch {
        /// The manifest.
        path: PathBuf,
        /// First differing field (JSON path).
        field: String,
        /// Value in the existing manifest.
        existing: String,
        /// Value of this run.
        requested: String,
    },
    /// A query named a scene that the dataset does not hold.
    #[error("scene {scene} is not in the dataset ({count} scenes)")]
    NoSuchScene {
        /// The requested index.
        scene: usize,
        /// Scenes in the dataset.
        count: usize,
    },
}

/// Result alias of the crate.
pub type Result<T, E = CollectError> = std::result::Result<T, E>;

pub(crate) fn config_err(field: impl Into<String>, reason: impl Into<String>) -> CollectError {
    CollectError::Config {
        field: field.into(),
        reason: reason.into(),
    }
}

pub(crate) fn format_err(
    path: impl Into<PathBuf>,
    field: impl Into<String>,
    reason: impl Into<String>,
) -> CollectError {
    CollectError::Format {
        path: path.into(),
        field: field.into(),
        reason: reason.into(),
    }
}

pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> CollectError {
    let path = path.into();
    move |source| CollectError::Io { path, source }
}
