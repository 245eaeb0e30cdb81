//! A node's settings, checked before it starts, and the `main` every node binary shares.
//!
//! A wrong key or value in a launch file is a configuration error: starting the node again
//! cannot fix it. A node binary written with [`node_main`] therefore checks its settings
//! (`$PARTA_SETTINGS`, parsed into its own type, then [`NodeSettings::check`]) before it joins
//! the graph; a bad one prints one line naming the key and exits with [`CONFIG_ERROR_EXIT`],
//! which the supervisor does not restart. Started as `BINARY --check-settings`, the node only
//! checks and exits: `parta launch --check` runs every node of a launch file so.

use std::fmt::Display;
use std::process::ExitCode;

use parta_schemas::names;
use serde::de::DeserializeOwned;

use crate::Runtime;

/// Exit status of a node whose settings are wrong (sysexits' `EX_CONFIG`): the supervisor
/// does not restart a node that exits with it, since the same settings fail the same way.
pub const CONFIG_ERROR_EXIT: u8 = 78;

/// The argument that makes a node binary check its settings and exit: 0 when they are valid,
/// [`CONFIG_ERROR_EXIT`] with the reason on stderr when not. Nothing else happens: no shared
/// memory, no ports, no hardware.
pub const CHECK_SETTINGS_ARG: &str = "--check-settings";

/// A node's settings type: parsed from the launch file's `[node.settings]` (use
/// `#[serde(deny_unknown_fields)]`, so a misspelled key is an error and not a default), then
/// checked for what parsing cannot see (ranges, consistency, files that must exist).
pub trait NodeSettings: DeserializeOwned {
    /// Why these settings cannot run, naming the key.
    fn check(&self) -> Result<(), String>;
}

/// Parses `text` (TOML) as `T` and checks it. A parse error names the key it is about
/// (`camera.width`), as far as the parser tells where it is.
pub fn parse_settings<T: NodeSettings>(text: &str) -> Result<T, String> {
    let settings: T = toml::from_str(text).map_err(|e| match key_at(text, e.span()) {
        Some(key) => format!("{key}: {}", e.message()),
        None => e.message().to_owned(),
    })?;
    settings.check()?;
    Ok(settings)
}

/// The dotted key of the `key = value` line `span` points into, with the table header above
/// it (`[camera]` then `width = 0` gives `camera.width`).
fn key_at(text: &str, span: Option<std::ops::Range<usize>>) -> Option<String> {
    let start = span?.start.min(text.len());
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next()?;
    let key = line.split_once('=')?.0.trim().trim_matches('"');
    if key.is_empty() || key.starts_with('[') {
        return None;
    }
    let table = text[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('[') && l.ends_with(']'))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_owned());
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_owned(),
    })
}

/// The `main` of a node binary: checks the settings (and with [`CHECK_SETTINGS_ARG`] stops
/// there), sets up tracing and the [`Runtime`] for node `name`, and runs `run`. A settings
/// error exits with [`CONFIG_ERROR_EXIT`]; a setup or run error prints its chain (no
/// backtrace: these are the user's errors, not the program's) and exits 1; `run`'s exit
/// code is the process's.
pub fn node_main<T, E>(name: &str, run: impl FnOnce(&Runtime, T) -> Result<ExitCode, E>) -> ExitCode
where
    T: NodeSettings,
    E: Display,
{
    let node = std::env::var(names::NODE_NAME_ENV).unwrap_or_else(|_| name.to_owned());
    let text = std::env::var(names::SETTINGS_ENV).unwrap_or_default();
    let checked = parse_settings::<T>(&text);
    if std::env::args().skip(1).any(|a| a == CHECK_SETTINGS_ARG) {
        return match checked {
            Ok(_) => {
                println!("node {node:?}: settings ok");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: node {node:?}: settings: {e}");
                ExitCode::from(CONFIG_ERROR_EXIT)
            }
        };
    }
    if let Err(e) = crate::clock_from_env() {
        // The graph's clock is configuration too: a typo there must not restart the node.
        eprintln!("error: node {node:?}: {}: {e}", names::CLOCK_ENV);
        return ExitCode::from(CONFIG_ERROR_EXIT);
    }
    let _telemetry = crate::telemetry::init(name);
    let settings = match checked {
        Ok(settings) => settings,
        Err(e) => {
            tracing::error!("settings: {e}");
            eprintln!("error: node {node:?}: settings: {e}");
            return ExitCode::from(CONFIG_ERROR_EXIT);
        }
    };
    let rt = match Runtime::builder(name).settings(&text).create() {
        Ok(rt) => rt,
        Err(e) => {
            tracing::error!("setup: {e}");
            eprintln!("error: node {node:?}: {e}");
            return ExitCode::FAILURE;
        }
    };
    match run(&rt, settings) {
        Ok(code) => code,
        Err(e) => {
            tracing::error!("{e:#}");
            eprintln!("error: node {node:?}: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Example {
        #[serde(default)]
        rate_hz: f64,
        mode: Mode,
    }

    #[derive(Debug, serde::Deserialize, PartialEq)]
    #[serde(rename_all = "snake_case")]
    enum Mode {
        Lockstep,
        Realtime,
    }

    impl NodeSettings for Example {
        fn check(&self) -> Result<(), String> {
            if self.rate_hz > 0.0 {
                Ok(())
            } else {
                Err(format!("rate_hz = {} must be > 0", self.rate_hz))
            }
        }
    }

    #[test]
    fn parse_errors_and_check_errors_name_the_key() {
        let ok: Example = parse_settings("rate_hz = 10.0\nmode = \"realtime\"").unwrap();
        assert_eq!(ok.mode, Mode::Realtime);
        let e = parse_settings::<Example>("rate_hz = 10.0\nmode = \"lockstop\"").unwrap_err();
        assert!(e.contains("lockstop") && e.contains("lockstep"), "{e}");
        let e =
            parse_settings::<Example>("rate_hz = 10.0\nmode = \"lockstep\"\nrate = 1").unwrap_err();
        assert!(e.contains("rate"), "{e}");
        let e = parse_settings::<Example>("mode = \"lockstep\"").unwrap_err();
        assert!(e.contains("rate_hz"), "{e}");
        let e = parse_settings::<Example>("rate_hz = \"fast\"\nmode = \"lockstep\"").unwrap_err();
        assert!(e.starts_with("rate_hz: "), "{e}");
        let e =
            parse_settings::<Example>("rate_hz = 1.0\nmode = \"lockstep\"\n[camera]\nwidth = 3")
                .unwrap_err();
        assert!(e.contains("camera"), "{e}");
        assert_eq!(
            key_at("a = 1\n[cam]\nwidth = 2\n", Some(16..17)).as_deref(),
            Some("cam.width")
        );
        assert_eq!(key_at("a = 1\n", None), None);
    }
}
