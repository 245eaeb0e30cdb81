//! `parta bench ipc`: one-way latency and throughput between two processes, for parta's
//! runtime, raw iceoryx2 with the same payload and waiting mode, and a Unix-domain socket that
//! copies, all in one run so they compare as ratios.
//!
//! Latency is measured from the moment the written message is sent (the stamp is taken just
//! before `send`) to the moment the receiver holds it, on `CLOCK_MONOTONIC`, which both
//! processes share. The sender writes every byte of every payload (as a camera would), paces
//! messages so the receiver is idle when each arrives, and discards a warm-up.
//!
//! Waiting modes: `event` sleeps in a WaitSet until the publisher's notification (how parta's
//! components wait); `busy` spins on receive (a lower bound, costing a whole core). The socket
//! waits in a blocking `read`.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use parta_runtime::{Ipc, Runtime, now_ns, qos};
use parta_schemas::topics::BenchTopic;
use parta_schemas::{MessageHeader, PlainHeader, Stamped};

/// Messages sent before measuring, to fault in pages and connect ports.
const WARMUP: u64 = 20;
/// Bytes before each socket message: sequence and send stamp.
const SOCKET_PREFIX: usize = 16;
/// Upper bound on bytes moved in one throughput run.
const THROUGHPUT_BYTES_CAP: usize = 4 << 30;

/// How messages travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Transport {
    /// parta-runtime's typed publisher/subscriber (stamping, validation, latency recording).
    Parta,
    /// iceoryx2 used directly, same payload type, header and service settings.
    Raw,
    /// A Unix-domain stream socket: the payload is copied through the kernel.
    Socket,
}

/// How the receiver waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum WaitMode {
    /// Sleep in a WaitSet until notified (socket: blocking read).
    Event,
    /// Spin on receive.
    Busy,
}

/// What a peer run measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Phase {
    /// Paced one-way latency.
    Latency,
    /// Back-to-back delivery rate.
    Throughput,
}

/// Arguments of `parta bench ipc`.
#[derive(Debug, Args)]
pub struct IpcBenchArgs {
    /// Payload sizes, bytes.
    #[arg(long, value_delimiter = ',', default_values_t = [64usize, 65_536, 2_560_000, 8_388_608])]
    pub sizes: Vec<usize>,
    /// Measured messages per latency run (after the warm-up).
    #[arg(long, default_value_t = 2000)]
    pub messages: u64,
    /// Messages per throughput run (fewer for large payloads: at most 4 GiB per run).
    #[arg(long, default_value_t = 2000)]
    pub throughput_messages: u64,
    /// Also write the result table (markdown) to this file.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
}

/// Arguments of the hidden receiving side.
#[derive(Debug, Args)]
pub struct PeerArgs {
    #[arg(long, value_enum)]
    transport: Transport,
    #[arg(long, value_enum)]
    mode: WaitMode,
    #[arg(long, value_enum)]
    phase: Phase,
    #[arg(long)]
    size: usize,
    #[arg(long)]
    messages: u64,
    /// Namespace (iceoryx2) or socket path.
    #[arg(long)]
    endpoint: String,
    /// Where to write the result line.
    #[arg(long)]
    result: PathBuf,
}

/// One measured case.
#[derive(Debug, Clone)]
pub struct CaseResult {
    /// Transport.
    pub transport: Transport,
    /// Wait mode.
    pub mode: WaitMode,
    /// Payload bytes.
    pub size: usize,
    /// Latency percentiles (ns): p50, p99, p99.9, max; and the sample count.
    pub latency: [u64; 4],
    /// Latency samples.
    pub count: u64,
    /// Delivered messages per second in the throughput run.
    pub msgs_per_s: f64,
    /// Fraction of throughput-run messages delivered (iceoryx2 overwrites the oldest when the
    /// receiver falls behind; the socket blocks the sender instead).
    pub delivered: f64,
}

fn cases() -> [(Transport, WaitMode); 5] {
    [
        (Transport::Parta, WaitMode::Event),
        (Transport::Raw, WaitMode::Event),
        (Transport::Socket, WaitMode::Event),
        (Transport::Parta, WaitMode::Busy),
        (Transport::Raw, WaitMode::Busy),
    ]
}

/// Runs every case and prints the table.
pub fn run(args: IpcBenchArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.messages > 0, "--messages must be > 0");
    anyhow::ensure!(
        !args.sizes.is_empty(),
        "--sizes must name at least one size"
    );
    let mut results = Vec::new();
    for &size in &args.sizes {
        anyhow::ensure!(size > 0, "--sizes: a payload of 0 bytes measures nothing");
        anyhow::ensure!(
            size <= BENCH_MAX,
            "--sizes: {size} bytes exceeds the bench topic's maximum of {BENCH_MAX}"
        );
        for (transport, mode) in cases() {
            let latency = run_case(transport, mode, Phase::Latency, size, args.messages)?;
            let throughput_messages = args
                .throughput_messages
                .min((THROUGHPUT_BYTES_CAP / size) as u64)
                .max(1);
            let throughput = run_case(
                transport,
                mode,
                Phase::Throughput,
                size,
                throughput_messages,
            )?;
            let result = CaseResult {
                transport,
                mode,
                size,
                latency: [latency.p50, latency.p99, latency.p999, latency.max],
                count: latency.count,
                msgs_per_s: throughput.rate,
                delivered: throughput.count as f64 / throughput_messages as f64,
            };
            eprintln!(
                "{:>8} B  {:<6} {:<5}  p50 {:>9.1} µs  p99 {:>9.1} µs  {:>10.0} msg/s",
                size,
                format!("{transport:?}").to_lowercase(),
                format!("{mode:?}").to_lowercase(),
                result.latency[0] as f64 / 1e3,
                result.latency[1] as f64 / 1e3,
                result.msgs_per_s
            );
            results.push(result);
        }
    }
    let table = markdown_table(&results);
    println!("{table}");
    if let Some(path) = args.markdown {
        std::fs::write(&path, &table).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

const BENCH_MAX: usize = <BenchTopic as parta_schemas::Topic>::DEFAULT_MAX_LEN;

/// Formats results as a markdown table with ratios against raw iceoryx2 and the socket.
pub fn markdown_table(results: &[CaseResult]) -> String {
    let find = |t: Transport, m: WaitMode, size: usize| {
        results
            .iter()
            .find(|r| r.transport == t && r.mode == m && r.size == size)
    };
    let mut out = String::from(
        "| payload | transport | wait | p50 µs | p99 µs | p99.9 µs | max µs | msg/s | delivered | p50 vs raw | p50 socket/this |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        let us = |ns: u64| format!("{:.1}", ns as f64 / 1e3);
        let vs_raw = find(Transport::Raw, r.mode, r.size)
            .filter(|_| r.transport != Transport::Socket)
            .map(|raw| format!("{:.2}×", r.latency[0] as f64 / raw.latency[0].max(1) as f64))
            .unwrap_or_else(|| "–".into());
        let socket_over = find(Transport::Socket, WaitMode::Event, r.size)
            .filter(|_| r.transport != Transport::Socket)
            .map(|s| format!("{:.1}×", s.latency[0] as f64 / r.latency[0].max(1) as f64))
            .unwrap_or_else(|| "–".into());
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {:.0} | {:.1} % | {} | {} |\n",
            human_bytes(r.size),
            format!("{:?}", r.transport).to_lowercase(),
            match (r.transport, r.mode) {
                (Transport::Socket, _) => "blocking read",
                (_, WaitMode::Event) => "event",
                (_, WaitMode::Busy) => "busy-poll",
            },
            us(r.latency[0]),
            us(r.latency[1]),
            us(r.latency[2]),
            us(r.latency[3]),
            r.msgs_per_s,
            r.delivered * 100.0,
            vs_raw,
            socket_over
        ));
    }
    out
}

fn human_bytes(size: usize) -> String {
    match size {
        s if s >= 1 << 20 && s % (1 << 20) == 0 => format!("{} MiB", s >> 20),
        s if s >= 1_000_000 => format!("{:.2} MB", s as f64 / 1e6),
        s if s >= 1 << 10 && s % (1 << 10) == 0 => format!("{} KiB", s >> 10),
        s => format!("{s} B"),
    }
}

struct PeerReport {
    count: u64,
    p50: u64,
    p99: u64,
    p999: u64,
    max: u64,
    rate: f64,
}

fn run_case(
    transport: Transport,
    mode: WaitMode,
    phase: Phase,
    size: usize,
    messages: u64,
) -> anyhow::Result<PeerReport> {
    let tag = format!("{}-{}", std::process::id(), now_ns() % 1_000_000_007);
    let result_path = std::env::temp_dir().join(format!("parta-bench-ipc-{tag}.txt"));
    let endpoint = match transport {
        Transport::Socket => std::env::temp_dir()
            .join(format!("parta-bench-ipc-{tag}.sock"))
            .display()
            .to_string(),
        _ => format!("parta-bench/{tag}"),
    };
    let exe = std::env::current_exe().context("locating the parta binary")?;
    let total = messages + WARMUP;
    let mut sender = Sender::new(transport, &endpoint, size)?;
    let mut peer = Command::new(exe)
        .args(["bench", "ipc-peer", "--transport"])
        .arg(format!("{transport:?}").to_lowercase())
        .arg("--mode")
        .arg(format!("{mode:?}").to_lowercase())
        .arg("--phase")
        .arg(format!("{phase:?}").to_lowercase())
        .args([
            "--size",
            &size.to_string(),
            "--messages",
            &total.to_string(),
        ])
        .args(["--endpoint", &endpoint, "--result"])
        .arg(&result_path)
        .stdout(Stdio::piped())
        .spawn()
        .context("starting the receiving process")?;
    let mut ready = String::new();
    if let Some(stdout) = peer.stdout.take() {
        BufReader::new(stdout).read_line(&mut ready)?;
    }
    if ready.trim() != "ready" {
        let _ = peer.kill();
        bail!("receiver did not start ({transport:?}, {size} B)");
    }
    sender.accept()?;
    std::thread::sleep(Duration::from_millis(20));

    // Pace latency runs so each message finds the receiver idle: the writer's own fill time
    // plus margin for the receiver to finish.
    let interval = match phase {
        Phase::Latency => {
            Duration::from_micros(100) + Duration::from_nanos((size as f64 * 0.75) as u64)
        }
        Phase::Throughput => Duration::ZERO,
    };
    let mut next = Instant::now();
    for sequence in 0..total {
        sender.send(sequence)?;
        if !interval.is_zero() {
            next += interval;
            let now = Instant::now();
            if next > now {
                let left = next - now;
                if left > Duration::from_millis(1) {
                    std::thread::sleep(left - Duration::from_micros(500));
                }
                while Instant::now() < next {
                    std::hint::spin_loop();
                }
            } else {
                next = now;
            }
        }
    }
    let status = wait_with_timeout(&mut peer, Duration::from_secs(30))?;
    drop(sender);
    anyhow::ensure!(
        status.success(),
        "receiver failed ({transport:?} {mode:?} {size} B): {status}"
    );
    let text = std::fs::read_to_string(&result_path)
        .with_context(|| format!("reading {}", result_path.display()))?;
    let _ = std::fs::remove_file(&result_path);
    let values: Vec<f64> = text
        .split_whitespace()
        .filter_map(|v| v.parse().ok())
        .collect();
    anyhow::ensure!(values.len() == 6, "malformed receiver result {text:?}");
    Ok(PeerReport {
        count: values[0] as u64,
        p50: values[1] as u64,
        p99: values[2] as u64,
        p999: values[3] as u64,
        max: values[4] as u64,
        rate: values[5],
    })
}

fn wait_with_timeout(
    child: &mut std::process::Child,
    timeout: Duration,
) -> anyhow::Result<std::process::ExitStatus> {
    let until = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if Instant::now() > until {
            let _ = child.kill();
            bail!("receiver did not finish within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

type RawPublisher = iceoryx2::port::publisher::Publisher<Ipc, [u8], PlainHeader>;
type RawSubscriber = iceoryx2::port::subscriber::Subscriber<Ipc, [u8], PlainHeader>;

type RawServices = (
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u8], PlainHeader>,
    iceoryx2::service::port_factory::event::PortFactory<Ipc>,
);

/// The raw iceoryx2 services, configured like parta-runtime's (same queue, overflow, ports).
fn raw_services(node: &Node<Ipc>, endpoint: &str) -> anyhow::Result<RawServices> {
    let data_name =
        ServiceName::new(&format!("{endpoint}/raw")).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let data = node
        .service_builder(&data_name)
        .publish_subscribe::<[u8]>()
        .user_header::<PlainHeader>()
        .max_publishers(qos::MAX_PUBLISHERS)
        .max_subscribers(qos::MAX_SUBSCRIBERS)
        .subscriber_max_buffer_size(qos::QUEUE_DEPTH)
        .subscriber_max_borrowed_samples(qos::MAX_BORROWED)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("raw service: {e:?}"))?;
    let event_name = ServiceName::new(&format!("{endpoint}/raw/~event"))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let event = node
        .service_builder(&event_name)
        .event()
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("raw event service: {e:?}"))?;
    Ok((data, event))
}

fn raw_node() -> anyhow::Result<Node<Ipc>> {
    set_log_level_from_env_or(LogLevel::Warn);
    NodeBuilder::new()
        .config(&Config::default())
        .create::<Ipc>()
        .map_err(|e| anyhow::anyhow!("node: {e:?}"))
}

enum Sender {
    Parta {
        _rt: Runtime,
        publisher: parta_runtime::Publisher<BenchTopic>,
        size: usize,
    },
    Raw {
        _node: Node<Ipc>,
        publisher: RawPublisher,
        notifier: iceoryx2::port::notifier::Notifier<Ipc>,
        size: usize,
    },
    Socket {
        listener: Option<UnixListener>,
        stream: Option<UnixStream>,
        path: PathBuf,
        buffer: Vec<u8>,
    },
}

impl Sender {
    fn new(transport: Transport, endpoint: &str, size: usize) -> anyhow::Result<Self> {
        Ok(match transport {
            Transport::Parta => {
                let rt = Runtime::builder("bench-sender")
                    .namespace(endpoint)
                    .create()?;
                let publisher = rt.publisher::<BenchTopic>().max_len(size).create()?;
                Sender::Parta {
                    _rt: rt,
                    publisher,
                    size,
                }
            }
            Transport::Raw => {
                let node = raw_node()?;
                let (data, event) = raw_services(&node, endpoint)?;
                let publisher = data
                    .publisher_builder()
                    .initial_max_slice_len(size)
                    .allocation_strategy(AllocationStrategy::Static)
                    .max_loaned_samples(2)
                    .create()
                    .map_err(|e| anyhow::anyhow!("raw publisher: {e:?}"))?;
                let notifier = event
                    .notifier_builder()
                    .create()
                    .map_err(|e| anyhow::anyhow!("raw notifier: {e:?}"))?;
                Sender::Raw {
                    _node: node,
                    publisher,
                    notifier,
                    size,
                }
            }
            Transport::Socket => {
                let path = PathBuf::from(endpoint);
                let _ = std::fs::remove_file(&path);
                let listener = UnixListener::bind(&path)
                    .with_context(|| format!("binding {}", path.display()))?;
                Sender::Socket {
                    listener: Some(listener),
                    stream: None,
                    path,
                    buffer: vec![0u8; SOCKET_PREFIX + size],
                }
            }
        })
    }

    fn accept(&mut self) -> anyhow::Result<()> {
        if let Sender::Socket {
            listener, stream, ..
        } = self
            && let Some(listener) = listener.take()
        {
            *stream = Some(listener.accept().context("accepting the receiver")?.0);
        }
        Ok(())
    }

    fn send(&mut self, sequence: u64) -> anyhow::Result<()> {
        let fill = (sequence % 251) as u8;
        match self {
            Sender::Parta {
                publisher, size, ..
            } => {
                let mut sample = publisher.loan_uninit(*size)?;
                for byte in sample.payload_mut() {
                    byte.write(fill);
                }
                // SAFETY: every byte of the payload was written just above.
                let sample = unsafe { sample.assume_init() };
                publisher.send(sample, 0)?;
            }
            Sender::Raw {
                publisher,
                notifier,
                size,
                ..
            } => {
                let mut sample = publisher
                    .loan_slice_uninit(*size)
                    .map_err(|e| anyhow::anyhow!("raw loan: {e:?}"))?;
                for byte in sample.payload_mut() {
                    byte.write(fill);
                }
                // SAFETY: every byte of the payload was written just above.
                let mut sample = unsafe { sample.assume_init() };
                *sample.user_header_mut() = PlainHeader {
                    message: MessageHeader::new(sequence, 0, now_ns()),
                };
                sample
                    .send()
                    .map_err(|e| anyhow::anyhow!("raw send: {e:?}"))?;
                let _ = notifier.notify();
            }
            Sender::Socket { stream, buffer, .. } => {
                buffer[SOCKET_PREFIX..].fill(fill);
                buffer[..8].copy_from_slice(&sequence.to_le_bytes());
                buffer[8..16].copy_from_slice(&now_ns().to_le_bytes());
                let stream = stream.as_mut().context("receiver not connected")?;
                stream.write_all(buffer).context("socket write")?;
            }
        }
        Ok(())
    }
}

impl Drop for Sender {
    fn drop(&mut self) {
        if let Sender::Socket { path, .. } = self {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// Records what the receiver saw and writes the result line.
struct Tally {
    histogram: Histogram<u64>,
    phase: Phase,
    received: u64,
    first_stamp: Option<u64>,
    last_receive: u64,
}

impl Tally {
    fn new(phase: Phase) -> anyhow::Result<Self> {
        Ok(Self {
            histogram: Histogram::new_with_bounds(1, 60_000_000_000, 3)?,
            phase,
            received: 0,
            first_stamp: None,
            last_receive: 0,
        })
    }

    /// Returns true once the last message (sequence `total - 1`) arrived.
    fn on_message(&mut self, sequence: u64, sent_ns: u64, received_ns: u64, total: u64) -> bool {
        if sequence >= WARMUP {
            match self.phase {
                Phase::Latency => {
                    self.histogram
                        .saturating_record(received_ns.saturating_sub(sent_ns).max(1));
                }
                Phase::Throughput => {
                    self.first_stamp.get_or_insert(sent_ns);
                }
            }
            self.received += 1;
            self.last_receive = received_ns;
        }
        sequence + 1 >= total
    }

    fn write(&self, path: &Path) -> anyhow::Result<()> {
        let h = &self.histogram;
        let rate = match self.first_stamp {
            Some(first) if self.last_receive > first => {
                self.received as f64 / ((self.last_receive - first) as f64 / 1e9)
            }
            _ => 0.0,
        };
        let line = format!(
            "{} {} {} {} {} {}\n",
            self.received,
            h.value_at_quantile(0.5),
            h.value_at_quantile(0.99),
            h.value_at_quantile(0.999),
            h.max(),
            rate
        );
        std::fs::write(path, line).with_context(|| format!("writing {}", path.display()))
    }
}

/// The receiving side: receive `messages`, then write the result line.
pub fn run_peer(args: PeerArgs) -> anyhow::Result<ExitCode> {
    let mut tally = Tally::new(args.phase)?;
    let total = args.messages;
    let ready = || -> anyhow::Result<()> {
        println!("ready");
        std::io::stdout().flush()?;
        Ok(())
    };
    match args.transport {
        Transport::Parta => {
            let rt = Runtime::builder("bench-receiver")
                .namespace(&args.endpoint)
                .create()?;
            let subscriber = match args.mode {
                WaitMode::Busy => rt.subscriber::<BenchTopic>().polling().create()?,
                WaitMode::Event => rt.subscriber::<BenchTopic>().create()?,
            };
            ready()?;
            let mut on_sample =
                |subscriber: &parta_runtime::Subscriber<BenchTopic>| -> anyhow::Result<bool> {
                    while let Some(sample) = subscriber.receive()? {
                        let now = now_ns();
                        let m = sample.header().message();
                        // Touch the payload's ends: the receiver really holds the data.
                        let p = sample.payload();
                        std::hint::black_box((p.first(), p.last()));
                        if tally.on_message(m.sequence, m.publish_stamp_ns, now, total) {
                            return Ok(true);
                        }
                    }
                    Ok(false)
                };
            match args.mode {
                WaitMode::Busy => while !on_sample(&subscriber)? {},
                WaitMode::Event => {
                    let events = parta_runtime::EventLoop::new()?;
                    let on_message = events.on_message(&subscriber)?;
                    let mut failure = None;
                    let mut finished = false;
                    events.run(None, |woken| {
                        if woken.by(&on_message) {
                            match on_sample(&subscriber) {
                                Ok(true) => {
                                    finished = true;
                                    return CallbackProgression::Stop;
                                }
                                Ok(false) => {}
                                Err(e) => {
                                    failure = Some(e);
                                    return CallbackProgression::Stop;
                                }
                            }
                        }
                        CallbackProgression::Continue
                    })?;
                    if let Some(e) = failure {
                        return Err(e);
                    }
                    anyhow::ensure!(finished, "interrupted before the last message");
                }
            }
        }
        Transport::Raw => {
            let node = raw_node()?;
            let (data, event) = raw_services(&node, &args.endpoint)?;
            let subscriber: RawSubscriber = data
                .subscriber_builder()
                .buffer_size(qos::QUEUE_DEPTH)
                .create()
                .map_err(|e| anyhow::anyhow!("raw subscriber: {e:?}"))?;
            let listener = event
                .listener_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("raw listener: {e:?}"))?;
            ready()?;
            let mut drain = || -> anyhow::Result<bool> {
                while let Some(sample) =
                    subscriber.receive().map_err(|e| anyhow::anyhow!("{e:?}"))?
                {
                    let now = now_ns();
                    let m = sample.user_header().message;
                    let p = sample.payload();
                    std::hint::black_box((p.first(), p.last()));
                    if tally.on_message(m.sequence, m.publish_stamp_ns, now, total) {
                        return Ok(true);
                    }
                }
                Ok(false)
            };
            match args.mode {
                WaitMode::Busy => while !drain()? {},
                WaitMode::Event => {
                    // Raw iceoryx2 all through, the WaitSet too: the baseline parta is
                    // compared with.
                    let waitset = iceoryx2::prelude::WaitSetBuilder::new()
                        .create::<parta_runtime::Ipc>()
                        .map_err(|e| anyhow::anyhow!("raw waitset: {e:?}"))?;
                    let guard = waitset.attach_notification(&listener)?;
                    let mut failure = None;
                    waitset.wait_and_process(|id| {
                        if id.has_event_from(&guard) {
                            let _ = listener.try_wait(|_| {});
                            match drain() {
                                Ok(true) => return CallbackProgression::Stop,
                                Ok(false) => {}
                                Err(e) => {
                                    failure = Some(e);
                                    return CallbackProgression::Stop;
                                }
                            }
                        }
                        CallbackProgression::Continue
                    })?;
                    if let Some(e) = failure {
                        return Err(e);
                    }
                }
            }
        }
        Transport::Socket => {
            let mut stream = UnixStream::connect(&args.endpoint)
                .with_context(|| format!("connecting {}", args.endpoint))?;
            ready()?;
            let mut buffer = vec![0u8; SOCKET_PREFIX + args.size];
            loop {
                stream.read_exact(&mut buffer).context("socket read")?;
                let now = now_ns();
                let sequence = u64::from_le_bytes(buffer[..8].try_into()?);
                let sent = u64::from_le_bytes(buffer[8..16].try_into()?);
                if tally.on_message(sequence, sent, now, total) {
                    break;
                }
            }
        }
    }
    tally.write(&args.result)?;
    Ok(ExitCode::SUCCESS)
}
