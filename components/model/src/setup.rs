//! What the perception nodes (segmenter, affordance) and the in-process evaluation share
//! before and around the networks: resolving and loading weights, checking settings without
//! loading them, and a panic guard around model calls. Here, in the model crate, so that the
//! two sibling processes depend on the model and not on each other.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::infer::{Perception, PerceptionConfig};
use crate::net::ModelError;

/// Largest cloud a perception node accepts by default, points (it sizes their shared memory).
pub const DEFAULT_MAX_POINTS: usize = 8192;

/// Why a perception node's weights or settings are unusable.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// No `weights` setting.
    #[error("settings.weights is required (path to a weights file written by `parta train`)")]
    NoWeights,
    /// The weights could not be loaded; the model error names the offending file.
    #[error("loading weights {path}: {source}")]
    Weights {
        /// The resolved weights path.
        path: PathBuf,
        /// What went wrong (boxed: model errors are large and this path is cold).
        source: Box<ModelError>,
    },
    /// A setting is out of range.
    #[error("settings.{key} = {value} {expected}")]
    Setting {
        /// The key.
        key: &'static str,
        /// Its value, as written.
        value: String,
        /// What it must be.
        expected: &'static str,
    },
}

/// Resolves a `weights` setting: relative paths are taken against the process's working
/// directory. The launcher passes no launch-file directory to its nodes and starts them in its
/// own working directory (the sim's `object.spec_file` is read the same way), so a launch file
/// run from the repository root can say `weights = "runs/x/model.safetensors"`.
pub fn resolve_path(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

/// Loads the weights a node's settings name.
pub fn load_perception(
    weights: Option<&Path>,
    config: &PerceptionConfig,
) -> Result<(Perception, PathBuf), SetupError> {
    let path = resolve_path(weights.ok_or(SetupError::NoWeights)?);
    if config.max_parts > parta_schemas::MAX_PARTS {
        return Err(SetupError::Setting {
            key: "perception.max_parts",
            value: config.max_parts.to_string(),
            expected: "must be at most MAX_PARTS (16): the wire carries no more",
        });
    }
    check_part_score_tau(config)?;
    let perception =
        Perception::load(&path, config.clone()).map_err(|source| SetupError::Weights {
            path: path.clone(),
            source: Box::new(source),
        })?;
    Ok((perception, path))
}

/// The settings both perception nodes share, checked without loading anything: positive
/// `report_every_s` (s), `deadline_ms` and `max_points`, and [`check_weights_setting`].
pub fn check_perception_node(
    weights: Option<&Path>,
    config: &PerceptionConfig,
    (report_every_s, deadline_ms, max_points): (f64, f64, usize),
) -> Result<(), SetupError> {
    positive_duration("report_every_s", report_every_s, 1.0)?;
    positive_duration("deadline_ms", deadline_ms, 1e-3)?;
    positive_count("max_points", max_points)?;
    check_part_score_tau(config)?;
    check_weights_setting(weights, config)
}

/// `perception.part_score_tau` is a score threshold: in [0, 1).
fn check_part_score_tau(config: &PerceptionConfig) -> Result<(), SetupError> {
    let tau = config.part_score_tau;
    if (0.0..1.0).contains(&tau) {
        Ok(())
    } else {
        Err(SetupError::Setting {
            key: "perception.part_score_tau",
            value: tau.to_string(),
            expected: "must be in [0, 1)",
        })
    }
}

/// What a perception node has once its shared settings are checked and its weights loaded.
pub struct PerceptionStart {
    /// The networks.
    pub perception: Perception,
    /// The resolved weights path.
    pub weights: PathBuf,
    /// Period of the info summary and the `health` heartbeat.
    pub report_every: Duration,
    /// Per-frame deadline.
    pub deadline: Duration,
}

/// Checks the settings both perception nodes share (as [`check_perception_node`]) and loads
/// the weights: what each does before it opens a port (a subscriber means the node is ready).
pub fn start_perception_node(
    weights: Option<&Path>,
    config: &PerceptionConfig,
    (report_every_s, deadline_ms, max_points): (f64, f64, usize),
) -> Result<PerceptionStart, SetupError> {
    let report_every = positive_duration("report_every_s", report_every_s, 1.0)?;
    let deadline = positive_duration("deadline_ms", deadline_ms, 1e-3)?;
    positive_count("max_points", max_points)?;
    let (perception, weights) = load_perception(weights, config)?;
    Ok(PerceptionStart {
        perception,
        weights,
        report_every,
        deadline,
    })
}

/// The checks of a node's weights settings that need no loading: the file is given and
/// exists (resolved as [`resolve_path`] does), and the perception settings fit the wire.
pub fn check_weights_setting(
    weights: Option<&Path>,
    config: &PerceptionConfig,
) -> Result<(), SetupError> {
    let path = resolve_path(weights.ok_or(SetupError::NoWeights)?);
    if !path.is_file() {
        return Err(SetupError::Setting {
            key: "weights",
            value: path.display().to_string(),
            expected: "must be a weights file written by `parta train`",
        });
    }
    if config.max_parts > parta_schemas::MAX_PARTS {
        return Err(SetupError::Setting {
            key: "perception.max_parts",
            value: config.max_parts.to_string(),
            expected: "must be at most MAX_PARTS (16): the wire carries no more",
        });
    }
    Ok(())
}

/// A positive, finite period in seconds or milliseconds from a setting.
pub fn positive_duration(
    key: &'static str,
    value: f64,
    unit_s: f64,
) -> Result<Duration, SetupError> {
    if value.is_finite() && value > 0.0 {
        Ok(Duration::from_secs_f64(value * unit_s))
    } else {
        Err(SetupError::Setting {
            key,
            value: value.to_string(),
            expected: "must be finite and > 0",
        })
    }
}

/// A count setting that must be > 0 (e.g. `max_points`, which sizes shared memory).
pub fn positive_count(key: &'static str, value: usize) -> Result<usize, SetupError> {
    if value > 0 {
        Ok(value)
    } else {
        Err(SetupError::Setting {
            key,
            value: value.to_string(),
            expected: "must be > 0",
        })
    }
}

/// Runs a model call, turning a panic inside the model into an error: a cloud that trips a bug
/// in the model must cost one frame, not the process (and a reload of the weights).
pub fn guarded<T>(f: impl FnOnce() -> Result<T, ModelError>) -> Result<T, String> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(e.to_string()),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(format!("model panicked: {msg}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_part_score_tau_outside_0_to_1_is_refused_by_its_key() {
        for tau in [-0.1, 1.0, f32::NAN, f32::INFINITY] {
            let config = PerceptionConfig {
                part_score_tau: tau,
                ..Default::default()
            };
            let err =
                check_perception_node(None, &config, (5.0, 150.0, 8192)).expect_err("a bad tau");
            assert!(
                err.to_string().contains("perception.part_score_tau"),
                "{tau}: {err}"
            );
            let Err(err) = load_perception(Some(Path::new("missing.safetensors")), &config) else {
                panic!("{tau}: loaded");
            };
            assert!(
                err.to_string().contains("perception.part_score_tau"),
                "{tau}: {err}"
            );
        }
        for tau in [0.0, 0.1, 0.99] {
            let config = PerceptionConfig {
                part_score_tau: tau,
                ..Default::default()
            };
            let err =
                check_perception_node(None, &config, (5.0, 150.0, 8192)).expect_err("no weights");
            assert!(matches!(err, SetupError::NoWeights), "{tau}: {err}");
        }
    }
}
