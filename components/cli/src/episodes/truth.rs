//! The ground truth of an episode: the sim's joint positions on `sim/object_state`, which the
//! policy never sees, and the clock every node reported on `health`.

use super::*;

/// One articulated part as the sim reported it during an episode.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PartTruth {
    /// Part id (as in label images).
    pub part_id: u16,
    /// `revolute` or `prismatic`.
    pub joint: &'static str,
    /// GAPartNet class name.
    pub class: String,
    /// Joint limits (rad or m).
    pub lower: f64,
    /// Fully open.
    pub upper: f64,
    /// Opening fraction in the first message seen.
    pub initial_fraction: f64,
    /// Largest opening fraction seen.
    pub max_fraction: f64,
    /// Opening fraction in the last message seen.
    pub final_fraction: f64,
    /// Joint position in the last message seen.
    pub final_position: f64,
}

/// What the ground-truth subscriber saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Truth {
    /// Parts in the order the sim lists them.
    pub parts: Vec<PartTruth>,
    /// `sim/object_state` messages received.
    pub messages: u64,
    /// Messages lost to queue overflow (the maximum may then be slightly under the truth).
    pub lost: u64,
    /// The furthest opening fraction over all parts through the episode, as
    /// `(sim time ns, fraction)`: the first message and every change of at least
    /// [`SERIES_STEP`] (not written out; [`Truth::at`] reads it).
    #[serde(skip)]
    pub series: Vec<(u64, f64)>,
    /// The clock each node reported on `health` (node name → `lockstep` / `realtime`), so a
    /// report shows what paced every process, not what its launch file asked for.
    pub node_clocks: BTreeMap<String, String>,
}

/// Resolution of [`Truth::series`] (fraction of the range).
pub const SERIES_STEP: f64 = 0.01;

impl Truth {
    /// The furthest opening fraction over all parts at sim time `t_ns` (the last recorded
    /// change at or before it), within [`SERIES_STEP`].
    pub fn at(&self, t_ns: u64) -> Option<f64> {
        let i = self.series.partition_point(|&(t, _)| t <= t_ns);
        (i > 0).then(|| self.series[i - 1].1)
    }

    /// The part that opened furthest.
    pub fn best(&self) -> Option<&PartTruth> {
        self.parts
            .iter()
            .max_by(|a, b| a.max_fraction.total_cmp(&b.max_fraction))
    }
}

/// Subscribes to `sim/object_state` in `namespace` until `stop` is set (and the queue is
/// drained once more), recording per part the opening fractions.
pub struct TruthRecorder {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Result<Truth>>,
}

impl TruthRecorder {
    /// Starts the subscriber; returns once it exists, so a graph started afterwards cannot
    /// publish before it listens.
    pub fn start(namespace: &str) -> Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let namespace = namespace.to_owned();
        let stop_flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("object-state".into())
            .spawn(move || record(&namespace, &stop_flag, ready_tx))
            .context("spawning the object_state recorder")?;
        match ready_rx.recv_timeout(Duration::from_secs(10)) {
            Ok(Ok(())) => Ok(Self { stop, thread }),
            Ok(Err(e)) => Err(anyhow!("object_state subscriber: {e}")),
            Err(_) => match thread.join() {
                Ok(Err(e)) => Err(e),
                _ => bail!("the object_state recorder did not start"),
            },
        }
    }

    /// Stops recording and returns what was seen.
    pub fn finish(self) -> Result<Truth> {
        self.stop.store(true, Ordering::Release);
        self.thread
            .join()
            .map_err(|_| anyhow!("the object_state recorder panicked"))?
    }
}

pub(super) fn record(
    namespace: &str,
    stop: &AtomicBool,
    ready: mpsc::Sender<Result<(), String>>,
) -> Result<Truth> {
    let setup = (|| -> Result<_> {
        let rt = Runtime::builder("eval-object-state")
            .namespace(namespace)
            .create()?;
        // Polling: the sim publishes every physics step; wake-ups would cost it a syscall each.
        let sub = rt.subscriber::<ObjectStateTopic>().polling().create()?;
        let health = rt.subscriber::<HealthTopic>().polling().create()?;
        Ok((rt, sub, health))
    })();
    let (_rt, sub, health) = match setup {
        Ok(v) => {
            let _ = ready.send(Ok(()));
            v
        }
        Err(e) => {
            let _ = ready.send(Err(format!("{e:#}")));
            return Err(e);
        }
    };
    let mut by_id: BTreeMap<u16, PartTruth> = BTreeMap::new();
    let mut order: Vec<u16> = Vec::new();
    let mut messages = 0u64;
    let mut series = Vec::new();
    let mut node_clocks = BTreeMap::new();
    // Invalid messages are logged and skipped; this observer has no health to report on.
    let mut monitor = parta_runtime::DeadlineMonitor::new(None);
    loop {
        let stopping = stop.load(Ordering::Acquire);
        while let Some(sample) = sub.try_next_valid(&mut monitor)? {
            messages += 1;
            let sim_time_ns = sample.header().sim_time_ns;
            for s in sample.payload() {
                let range = s.upper - s.lower;
                let fraction = if range > 0.0 {
                    (s.position - s.lower) / range
                } else {
                    0.0
                };
                let entry = by_id.entry(s.part_id).or_insert_with(|| {
                    order.push(s.part_id);
                    PartTruth {
                        part_id: s.part_id,
                        joint: match JointKind::try_from(s.joint) {
                            Ok(JointKind::Revolute) => "revolute",
                            Ok(JointKind::Prismatic) => "prismatic",
                            Err(_) => "unknown",
                        },
                        class: PartClass::try_from(s.class).map_or_else(
                            |v| format!("class {v}"),
                            |c| c.gapartnet_name().to_owned(),
                        ),
                        lower: s.lower,
                        upper: s.upper,
                        initial_fraction: fraction,
                        max_fraction: fraction,
                        final_fraction: fraction,
                        final_position: s.position,
                    }
                });
                entry.max_fraction = entry.max_fraction.max(fraction);
                entry.final_fraction = fraction;
                entry.final_position = s.position;
            }
            let furthest = by_id
                .values()
                .map(|p| p.final_fraction)
                .fold(f64::NEG_INFINITY, f64::max);
            if series
                .last()
                .is_none_or(|&(_, f): &(u64, f64)| (furthest - f).abs() >= SERIES_STEP)
            {
                series.push((sim_time_ns, furthest));
            }
        }
        while let Ok(Some(report)) = health.receive() {
            let report = report.payload()[0];
            let clock = GraphClock::try_from(report.clock)
                .map_or_else(|v| format!("clock {v}"), |c| c.as_str().to_owned());
            if let Ok(node) = parta_schemas::name_from_wire(&report.node) {
                node_clocks.insert(node.to_owned(), clock);
            }
        }
        if stopping {
            break;
        }
        // A 4-deep queue against one message per physics step: polled often enough that the
        // maximum is seen (losses are counted and reported).
        std::thread::sleep(Duration::from_micros(500));
    }
    Ok(Truth {
        parts: order.iter().map(|id| by_id[id].clone()).collect(),
        messages,
        lost: sub.stats().lost,
        series,
        node_clocks,
    })
}
