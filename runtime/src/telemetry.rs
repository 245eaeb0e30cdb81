//! Logging and tracing for parta processes.
//!
//! Log lines go to stderr, filtered by `RUST_LOG` (default `info`). When `PARTA_TRACE_DIR` is
//! set, every span is also written as a Chrome trace (`{dir}/{node}-{pid}.json`) that
//! Perfetto or `chrome://tracing` opens, one file per process.

use tracing_subscriber::prelude::*;
use tracing_subscriber::{EnvFilter, fmt};

/// Environment variable naming the directory for Chrome/Perfetto trace files.
pub const TRACE_DIR_ENV: &str = "PARTA_TRACE_DIR";

/// Keeps the trace file open; flushes it when dropped. Hold it for the life of `main`.
pub struct TelemetryGuard {
    _chrome: Option<tracing_chrome::FlushGuard>,
}

/// Installs the global subscriber for process `node`. Safe to call once per process; a second
/// call leaves the first subscriber in place.
pub fn init(node: &str) -> TelemetryGuard {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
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
