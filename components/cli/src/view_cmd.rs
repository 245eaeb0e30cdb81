//! `parta view` and `parta launch --view`: a graph served live to Foxglove over its WebSocket
//! protocol ([`parta_record::live`]).

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use anyhow::Context;
use parta_introspect::discover::{choose_namespace, services};
use parta_record::capture::CaptureOptions;
use parta_record::live::{DEFAULT_MAX_RATE_HZ, LiveOptions, LiveSummary, default_topics, serve};

/// `parta view`.
#[derive(clap::Args, Debug)]
pub struct ViewArgs {
    /// The graph's namespace (the only running graph when omitted).
    #[arg(long)]
    namespace: Option<String>,
    /// Where to listen, HOST:PORT (port 0: any free port; host 0.0.0.0: the whole network).
    #[arg(long, default_value = DEFAULT_LISTEN)]
    listen: String,
    /// Topics to serve, comma-separated (default: every topic with a view, i.e. all but
    /// camera/labels and robot/setpoint).
    #[arg(long, value_delimiter = ',')]
    topics: Option<Vec<String>>,
    /// Messages per second and topic at most (a viewer needs a screen's rate, not the 500 Hz
    /// of the state streams).
    #[arg(long, default_value_t = DEFAULT_MAX_RATE_HZ)]
    max_rate_hz: f64,
    /// Also serve each depth frame as an image (~38 MB/s at the main graph's 15 Hz).
    #[arg(long)]
    depth_image: bool,
    /// Stop after this many seconds (default: until Ctrl-C or the graph ends).
    #[arg(long)]
    duration_s: Option<f64>,
}

/// `127.0.0.1` and Foxglove's default port ([`parta_record::live::DEFAULT_PORT`]): this machine only, nothing
/// exposed by default.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";

/// Splits `HOST:PORT` (the host may be a bracketed IPv6 address).
pub fn parse_listen(text: &str) -> anyhow::Result<(String, u16)> {
    let (host, port) = text
        .rsplit_once(':')
        .with_context(|| format!("{text:?}: expected HOST:PORT"))?;
    let port: u16 = port
        .parse()
        .with_context(|| format!("{text:?}: port {port:?} is not 0..=65535"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    anyhow::ensure!(!host.is_empty(), "{text:?}: the host is empty");
    Ok((host.to_string(), port))
}

struct Choices {
    /// The flag the address came from, for errors.
    listen_flag: &'static str,
    topics: Option<Vec<String>>,
    depth_image: bool,
    duration_s: Option<f64>,
    max_rate_hz: f64,
    until_graph_ends: bool,
}

fn options(listen: &str, choices: Choices) -> anyhow::Result<LiveOptions> {
    let Choices {
        listen_flag,
        topics,
        depth_image,
        duration_s,
        max_rate_hz,
        until_graph_ends,
    } = choices;
    let (host, port) = parse_listen(listen).context(listen_flag)?;
    anyhow::ensure!(
        max_rate_hz.is_finite() && max_rate_hz > 0.0,
        "--max-rate-hz {max_rate_hz}: must be finite and > 0"
    );
    let duration = match duration_s {
        Some(s) if s.is_finite() && s > 0.0 => Some(std::time::Duration::from_secs_f64(s)),
        Some(s) => anyhow::bail!("--duration-s {s}: must be finite and > 0"),
        None => None,
    };
    Ok(LiveOptions {
        capture: CaptureOptions {
            topics: topics
                .unwrap_or_else(|| default_topics().iter().map(|t| t.to_string()).collect()),
            duration,
            until_graph_ends,
            max_rate_hz: Some(max_rate_hz),
        },
        host,
        port,
        depth_image,
    })
}

fn announce(namespace: &str, host: &str, port: u16) {
    eprintln!(
        "live view of {namespace} on ws://{host}:{port} (Foxglove: Open connection → Foxglove WebSocket)"
    );
}

fn report(summary: &LiveSummary) {
    let total: u64 = summary.messages.values().sum();
    eprintln!(
        "live view: {total} messages in {:.1} s, at most {} clients at once",
        summary.seconds, summary.peak_clients
    );
    for (topic, behind) in summary.views_behind.iter().filter(|(_, n)| **n > 0) {
        eprintln!("  {topic}: {behind} messages dropped while the views were behind");
    }
    let throttled: u64 = summary.throttled.values().sum();
    if throttled > 0 {
        eprintln!("  {throttled} messages above the rate limit skipped");
    }
}

/// `parta view`: attach to a running graph and serve it until Ctrl-C or the graph ends.
pub fn run(args: ViewArgs) -> anyhow::Result<ExitCode> {
    let namespace = choose_namespace(&services()?, args.namespace.as_deref())?;
    let options = options(
        &args.listen,
        Choices {
            listen_flag: "--listen",
            topics: args.topics,
            depth_image: args.depth_image,
            duration_s: args.duration_s,
            max_rate_hz: args.max_rate_hz,
            until_graph_ends: true,
        },
    )?;
    let stop = AtomicBool::new(false);
    let summary = serve(&namespace, &options, &stop, |port| {
        announce(&namespace, &options.host, port)
    })?;
    report(&summary);
    Ok(ExitCode::SUCCESS)
}

/// A live view beside a launched graph, on a thread of the launcher.
pub struct BesideLaunch {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<anyhow::Result<LiveSummary>>,
}

impl BesideLaunch {
    /// Starts serving `namespace` on `listen` and returns once clients can connect (or with
    /// the reason they never will: a bad address, a port in use).
    pub fn start(namespace: &str, listen: &str) -> anyhow::Result<Self> {
        // The graph is not up yet: the view waits for its publishers rather than ending.
        let options = options(
            listen,
            Choices {
                listen_flag: "--view",
                topics: None,
                depth_image: false,
                duration_s: None,
                max_rate_hz: DEFAULT_MAX_RATE_HZ,
                until_graph_ends: false,
            },
        )?;
        let stop = Arc::new(AtomicBool::new(false));
        let (listening_tx, listening) = std::sync::mpsc::channel();
        let thread = {
            let (stop, namespace) = (stop.clone(), namespace.to_string());
            let failed = listening_tx.clone();
            std::thread::Builder::new()
                .name("live-view".into())
                .spawn(move || {
                    let served = serve(&namespace, &options, &stop, |port| {
                        announce(&namespace, &options.host, port);
                        let _ = listening_tx.send(Ok(()));
                    });
                    if let Err(e) = &served {
                        let _ = failed.send(Err(e.to_string()));
                    }
                    Ok(served?)
                })
                .context("live view thread")?
        };
        match listening.recv() {
            Ok(Ok(())) => Ok(Self { stop, thread }),
            Ok(Err(reason)) => anyhow::bail!("--view: {reason}"),
            Err(_) => anyhow::bail!("--view {listen}: the live view thread ended"),
        }
    }

    /// Stops serving and reports what was served.
    pub fn finish(self) -> anyhow::Result<()> {
        self.stop.store(true, Ordering::Relaxed);
        let summary = self
            .thread
            .join()
            .map_err(|_| anyhow::anyhow!("the live view thread panicked"))??;
        report(&summary);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parta_record::live::DEFAULT_PORT;

    #[test]
    fn listen_addresses_split_into_host_and_port() {
        assert_eq!(
            parse_listen("127.0.0.1:8765").unwrap(),
            ("127.0.0.1".into(), 8765)
        );
        assert_eq!(parse_listen("0.0.0.0:0").unwrap(), ("0.0.0.0".into(), 0));
        assert_eq!(parse_listen("[::1]:9000").unwrap(), ("::1".into(), 9000));
        assert_eq!(parse_listen(DEFAULT_LISTEN).unwrap().1, DEFAULT_PORT);
        for bad in ["8765", "host:", "host:70000", ":8765", "host:-1"] {
            let err = parse_listen(bad).expect_err(bad).to_string();
            assert!(err.contains(bad), "{bad}: {err}");
        }
    }

    fn choices(duration_s: Option<f64>, max_rate_hz: f64) -> Choices {
        Choices {
            listen_flag: "--listen",
            topics: None,
            depth_image: false,
            duration_s,
            max_rate_hz,
            until_graph_ends: true,
        }
    }

    #[test]
    fn options_refuse_a_bad_duration_or_rate_and_default_to_the_viewable_topics() {
        let o = options("127.0.0.1:0", choices(Some(2.5), 30.0)).unwrap();
        assert_eq!(o.capture.topics.len(), default_topics().len());
        assert!(!o.capture.topics.iter().any(|t| t == "robot/setpoint"));
        assert_eq!(
            o.capture.duration,
            Some(std::time::Duration::from_millis(2500))
        );
        assert_eq!(o.capture.max_rate_hz, Some(30.0));
        assert!(o.capture.until_graph_ends);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let err = options("127.0.0.1:0", choices(Some(bad), 30.0)).expect_err("duration");
            assert!(err.to_string().contains("--duration-s"), "{err}");
            let err = options("127.0.0.1:0", choices(None, bad)).expect_err("rate");
            assert!(err.to_string().contains("--max-rate-hz"), "{err}");
        }
        let err = options("nohost", choices(None, 30.0)).expect_err("address");
        assert_eq!(
            format!("{err:#}"),
            "--listen: \"nohost\": expected HOST:PORT"
        );
    }
}
