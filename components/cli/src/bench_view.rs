//! `parta bench view`: what a live view with a client watching everything costs a launched
//! graph — the nodes' own compute and receive medians with and without it, the view's CPU, and
//! what it sends.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use anyhow::Context;
use parta_introspect::watch::watch;
use parta_record::capture::CaptureOptions;
use parta_record::live::{DEFAULT_MAX_RATE_HZ, LiveOptions, default_topics, serve};
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

use crate::inspect::{Launched, cpu_time_s, node_medians_ms, window};

/// `parta bench view`.
#[derive(clap::Args, Debug)]
pub struct ViewBenchArgs {
    /// The graph to launch (in a namespace of its own); it is stopped at the end.
    #[arg(long, default_value = "launch/sim.toml")]
    launch: PathBuf,
    /// Rounds of (no view, view with a client on every channel) windows.
    #[arg(long, default_value_t = 2)]
    rounds: usize,
    /// Length of each window, s.
    #[arg(long, default_value_t = 6.0)]
    window_s: f64,
    /// Serve the depth frames as images too.
    #[arg(long)]
    depth_image: bool,
}

/// A client that subscribes to every advertised channel and counts what arrives.
struct Watcher {
    stop: Arc<AtomicBool>,
    bytes: Arc<AtomicU64>,
    messages: Arc<AtomicU64>,
    thread: std::thread::JoinHandle<anyhow::Result<()>>,
}

impl Watcher {
    fn start(port: u16) -> anyhow::Result<Self> {
        let mut request = format!("ws://127.0.0.1:{port}").into_client_request()?;
        request
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse()?);
        let (mut ws, _) = tungstenite::connect(request).context("connecting to the live view")?;
        if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
            s.set_read_timeout(Some(Duration::from_millis(100)))?;
        }
        let (stop, bytes, messages) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicU64::new(0)),
            Arc::new(AtomicU64::new(0)),
        );
        let thread = {
            let (stop, bytes, messages) = (stop.clone(), bytes.clone(), messages.clone());
            std::thread::spawn(move || -> anyhow::Result<()> {
                let mut next_subscription = 0u32;
                while !stop.load(Ordering::Relaxed) {
                    match ws.read() {
                        Ok(Message::Text(text)) => {
                            let v: serde_json::Value = serde_json::from_str(&text)?;
                            if v["op"] == "advertise" {
                                let subscriptions: Vec<_> = v["channels"]
                                    .as_array()
                                    .into_iter()
                                    .flatten()
                                    .map(|c| {
                                        next_subscription += 1;
                                        serde_json::json!({"id": next_subscription, "channelId": c["id"]})
                                    })
                                    .collect();
                                ws.send(Message::text(
                                    serde_json::json!({"op": "subscribe", "subscriptions": subscriptions})
                                        .to_string(),
                                ))?;
                            }
                        }
                        Ok(Message::Binary(b)) => {
                            bytes.fetch_add(b.len() as u64, Ordering::Relaxed);
                            messages.fetch_add(1, Ordering::Relaxed);
                        }
                        Ok(_) => {}
                        Err(tungstenite::Error::Io(e))
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                            ) => {}
                        Err(e) => return Err(e.into()),
                    }
                }
                let _ = ws.close(None);
                Ok(())
            })
        };
        Ok(Self {
            stop,
            bytes,
            messages,
            thread,
        })
    }

    fn finish(self) -> anyhow::Result<(u64, u64)> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .join()
            .map_err(|_| anyhow::anyhow!("the watching client panicked"))??;
        Ok((
            self.bytes.load(Ordering::Relaxed),
            self.messages.load(Ordering::Relaxed),
        ))
    }
}

/// `parta bench view`.
pub fn run(args: ViewBenchArgs) -> anyhow::Result<ExitCode> {
    let window = window(args.window_s)?;
    let namespace = format!("parta/view-bench-{}", std::process::id());
    let mut launched = Launched::for_bench(&args.launch, &namespace)?;
    println!(
        "{:<6} {:<10} {:>16} {:>16} {:>18} {:>12} {:>10}",
        "round",
        "view",
        "compute p50 ms",
        "receive p50 ms",
        "bench CPU % core",
        "sent MB/s",
        "msgs/s"
    );
    let never = AtomicBool::new(false);
    let mut totals = [(0.0, 0.0, 0.0, 0.0); 2];
    for round in 1..=args.rounds {
        for arm in [0, 1] {
            let cpu = cpu_time_s();
            let served = if arm == 1 {
                let stop = Arc::new(AtomicBool::new(false));
                let (port_tx, port) = std::sync::mpsc::channel();
                let options = LiveOptions {
                    capture: CaptureOptions {
                        topics: default_topics().iter().map(|t| t.to_string()).collect(),
                        duration: None,
                        until_graph_ends: false,
                        max_rate_hz: Some(DEFAULT_MAX_RATE_HZ),
                    },
                    host: "127.0.0.1".into(),
                    port: 0,
                    depth_image: args.depth_image,
                };
                let server = {
                    let (stop, namespace) = (stop.clone(), namespace.clone());
                    std::thread::spawn(move || {
                        serve(&namespace, &options, &stop, |p| {
                            let _ = port_tx.send(p);
                        })
                    })
                };
                let port = port
                    .recv_timeout(Duration::from_secs(10))
                    .context("the live view did not start")?;
                Some((stop, server, Watcher::start(port)?))
            } else {
                None
            };
            let observed = watch(&namespace, &[], window, &never)?;
            let (mut sent_bytes, mut sent_messages) = (0, 0);
            if let Some((stop, server, watcher)) = served {
                (sent_bytes, sent_messages) = watcher.finish()?;
                stop.store(true, Ordering::Relaxed);
                server
                    .join()
                    .map_err(|_| anyhow::anyhow!("the live view panicked"))??;
            }
            let seconds = window.as_secs_f64();
            let cpu_share = (cpu_time_s() - cpu) / seconds * 100.0;
            launched.check_round(round, &observed, window)?;
            let (compute, receive) = node_medians_ms(&observed);
            let mb_s = sent_bytes as f64 / 1e6 / seconds;
            totals[arm].0 += compute;
            totals[arm].1 += receive;
            totals[arm].2 += cpu_share;
            totals[arm].3 += mb_s;
            println!(
                "{round:<6} {:<10} {compute:>16.3} {receive:>16.3} {cpu_share:>18.2} {mb_s:>12.2} {:>10.0}",
                if arm == 0 { "none" } else { "1 client" },
                sent_messages as f64 / seconds
            );
        }
    }
    let ratio = |a: f64, b: f64| if a > 0.0 { b / a } else { f64::NAN };
    let rounds = args.rounds as f64;
    println!(
        "view / none: compute {:.3}×, receive {:.3}×; the view's CPU {:.2} % of a core \
         (without: {:.2} %), {:.2} MB/s to its client",
        ratio(totals[0].0, totals[1].0),
        ratio(totals[0].1, totals[1].1),
        totals[1].2 / rounds,
        totals[0].2 / rounds,
        totals[1].3 / rounds
    );
    Ok(ExitCode::SUCCESS)
}
