//! Typed errors of the crate.

use std::path::PathBuf;

/// Everything that can go wrong when building, loading or saving a world or an object.
///
/// Each variant names what was wrong: the spec field (as a path such as
/// `links[2].joint.limits`), the config field, or the file.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// A field of an [`ObjectSpec`](crate::ObjectSpec) is out of range or inconsistent.
    #[error("invalid object spec: field `{field}`: {reason}")]
    InvalidSpec {
        /// Path of the offending field, e.g. `links[2].joint.limits`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A configuration value (world, gripper, camera, generator) is out of range.
    #[error("invalid config: field `{field}`: {reason}")]
    InvalidConfig {
        /// Name of the offending field, e.g. `gripper.max_opening`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("i/o error on `{path}`: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A JSON document could not be parsed as an object spec.
    #[error("cannot parse object spec `{path}`: {source}")]
    Json {
        /// The file (or `<string>` when parsed from memory).
        path: PathBuf,
        /// The parser error, with line and column.
        #[source]
        source: serde_json::Error,
    },
    /// A URDF file could not be parsed or turned into rapier bodies.
    #[error("cannot load URDF `{path}`: {reason}")]
    Urdf {
        /// The URDF file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A mesh of a URDF link could not be found, read or turned into colliders.
    #[error("URDF `{urdf}`: link `{link}`: mesh `{uri}`: {reason}")]
    Mesh {
        /// The URDF file.
        urdf: PathBuf,
        /// The link whose geometry names the mesh.
        link: String,
        /// The mesh's filename as the URDF gives it.
        uri: String,
        /// What went wrong.
        reason: String,
    },
    /// An index or id given to a world query does not exist.
    #[error("unknown {what} {index}")]
    Unknown {
        /// Kind of thing looked up (`link`, `part`).
        what: &'static str,
        /// The index or id.
        index: usize,
    },
}

/// Result alias of the crate.
pub type Result<T, E = WorldError> = std::result::Result<T, E>;

pub(crate) fn spec_err(field: impl Into<String>, reason: impl Into<String>) -> WorldError {
    WorldError::InvalidSpec {
        field: field.into(),
        reason: reason.into(),
    }
}

pub(crate) fn config_err(field: impl Into<String>, reason: impl Into<String>) -> WorldError {
    WorldError::InvalidConfig {
        field: field.into(),
        reason: reason.into(),
    }
}
