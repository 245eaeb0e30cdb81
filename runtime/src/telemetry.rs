//! Logging and tracing for parta processes.
//!
//! Log lines go to stderr, filtered by `RUST_LOG` (default `info`). When `PARTA_TRACE_DIR` is
//! set, every span is also written as a Chrome trace (`{dir}/{node}-{pid}.json`) that
//! Perfetto or `chrome://tracing` opens, one file per process.

use tracing_subscriber::prelude::*;
use tracing_subscriber::{EnvFilter, fmt};

/// Environment variable naming the directory for Chrome/Perfetto trace files.
pub const TRACE_DIR_ENV: &str = "PARTA_TRACE_DIR";

/// Environment variable naming a file where a node writes its exit report (JSON), for
/// benchmarks and tests that run the real binary and read what it measured.
pub const REPORT_FILE_ENV: &str = "PARTA_REPORT_FILE";

/// Writes `report` as JSON to `$PARTA_REPORT_FILE`, if set (write to a temporary name, then
/// rename, so a reader never sees half a report).
pub fn write_report<T: serde::Serialize>(report: &T) -> std::io::Result<()> {
    let Some(path) = std::env::var_os(REPORT_FILE_ENV) else {
        return Ok(());
    };
    let path = std::path::PathBuf::from(path);
    let text = serde_json::to_string_pretty(report).map_err(std::io::Error::other)?;
    let partial = path.with_extension("partial");
    std::fs::write(&partial, text)?;
    std::fs::rename(&partial, &path)
}

/// Keeps the trace file open; flushes it when dropped. Hold it for the life of `main`.
pub struct TelemetryGuard {
    _chrome: Option<tracing_chrome::FlushGuard>,
}

/// Installs the global subscriber for process `node`. Safe to call once per process; a second
/// call leaves the first subscriber in place.
pub fn init(node: &str) -> TelemetryGuard {
    init_with_default(node, "info")
}

/// [`init`] with another filter than `info` when `RUST_LOG` is unset: a tool whose progress
/// bar shares the terminal (`parta eval`) logs less unless asked for more.
pub fn init_with_default(node: &str, default_filter: &str) -> TelemetryGuard {
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default_filter));
    // Colour only for a terminal: logs piped through the launcher or into files stay plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let fmt_layer = fmt::layer()
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(ansi);
    let (chrome, guard) = match std::env::var_os(TRACE_DIR_ENV) {
        Some(dir) => {
            let path =
                std::path::Path::new(&dir).join(format!("{node}-{}.json", std::process::id()));
            let (layer, guard) = tracing_chrome::ChromeLayerBuilder::new()
                .file(path)
                .include_args(true)
                .build();
            (Some(layer), Some(guard))
        }
        None => (None, None),
    };
    let _ = tracing_subscriber::registry()
        .with(filter)
        .with(fmt_layer)
        .with(chrome)
        .try_init();
    TelemetryGuard { _chrome: guard }
}
