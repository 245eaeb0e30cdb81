//! What a watch means: per-topic rates, and the profile of the chain from camera frame to
//! setpoint. Pure functions of an [`Observed`], so they are tested without a graph.

use std::collections::{BTreeMap, HashMap};

use hdrhistogram::Histogram;
use parta_runtime::LatencySummary;
use parta_schemas::StageKind;
use parta_schemas::Topic;
use parta_schemas::topics::*;

use crate::topics::{Record, topic_index};
use crate::watch::Observed;

fn histogram() -> Histogram<u64> {
    parta_runtime::kit::histogram()
}

/// One topic's line of `parta topics`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TopicRow {
    /// Topic name.
    pub topic: String,
    /// Registered publishers.
    pub publishers: usize,
    /// Registered subscribers (the tool's own included).
    pub subscribers: usize,
    /// Messages published inside the window (received by the tool + missed by it).
    pub messages: u64,
    /// Messages per second over the window.
    pub rate_hz: f64,
    /// Mean message size, bytes (header + payload).
    pub mean_bytes: f64,
    /// Bytes per second.
    pub bandwidth_bytes_per_s: f64,
    /// Messages the tool's subscriber missed.
    pub lost: u64,
    /// Invalid messages the tool dropped.
    pub invalid: u64,
}

/// Per-topic rates over the window, every topic that has a service (silent ones at 0 Hz).
pub fn topic_rows(observed: &Observed) -> Vec<TopicRow> {
    let window_s = (observed.end_ns.saturating_sub(observed.start_ns)) as f64 * 1e-9;
    let mut counts: BTreeMap<usize, (u64, u64)> = BTreeMap::new();
    for r in &observed.records {
        let c = counts.entry(r.topic as usize).or_default();
        c.0 += 1;
        c.1 += r.bytes as u64;
    }
    let mut rows: Vec<TopicRow> = observed
        .ports
        .iter()
        .map(|(topic, ports)| {
            let (received, bytes) = topic_index(topic)
                .and_then(|i| counts.get(&i).copied())
                .unwrap_or_default();
            // The sequence numbers say what the tool missed: published = received + lost.
            let messages = received + ports.lost;
            let mean_bytes = if received > 0 {
                bytes as f64 / received as f64
            } else {
                0.0
            };
            TopicRow {
                topic: topic.clone(),
                publishers: ports.publishers,
                subscribers: ports.subscribers,
                messages,
                rate_hz: if window_s > 0.0 {
                    messages as f64 / window_s
                } else {
                    0.0
                },
                mean_bytes,
                bandwidth_bytes_per_s: if window_s > 0.0 {
                    mean_bytes * messages as f64 / window_s
                } else {
                    0.0
                },
                lost: ports.lost,
                invalid: ports.invalid,
            }
        })
        .collect();
    rows.sort_by_key(|r| topic_index(&r.topic).unwrap_or(usize::MAX));
    rows
}

/// The stages of the chain, in order: where a camera frame's consequences are published.
pub const CHAIN: [&str; 7] = [
    DepthTopic::NAME,
    CloudTopic::NAME,
    PartsTopic::NAME,
    AffordanceTopic::NAME,
    MotionGoalTopic::NAME,
    "motion/status (goal accepted)",
    "robot/setpoint (first after)",
];

/// Who does the work between a chain stage and the next.
pub const HOP_OWNERS: [&str; 6] = [
    "sensor",
    "segmenter",
    "affordance",
    "policy",
    "trajectory",
    "trajectory",
];

/// Latency quantiles in a report, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Quantiles {
    /// Samples.
    pub count: u64,
    /// Mean, ns.
    pub mean_ns: f64,
    /// Quantiles and max, ns.
    #[serde(flatten)]
    pub summary: LatencySummary,
}

impl Quantiles {
    fn of(h: &Histogram<u64>) -> Self {
        Self {
            count: h.len(),
            mean_ns: if h.is_empty() { 0.0 } else { h.mean() },
            summary: LatencySummary::of(h),
        }
    }
}

/// One hop of the chain: from a stage's publish to the next stage's publish, same frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Hop {
    /// Upstream topic.
    pub from: String,
    /// Downstream topic.
    pub to: String,
    /// The node doing the work in between.
    pub node: String,
    /// Publish-to-publish latency (receive + compute + publish).
    pub latency: Quantiles,
}

/// One node's own measurements, merged over the window's report intervals.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NodeRow {
    /// Node name.
    pub node: String,
    /// Its compute stages, by output topic.
    pub compute: BTreeMap<String, Quantiles>,
    /// Its receive (IPC) stages, by input topic.
    pub receive: BTreeMap<String, Quantiles>,
    /// Deadline misses reported inside the window.
    pub deadline_misses: u64,
    /// Report intervals merged.
    pub intervals: usize,
}

/// A graph's latency profile over one window.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Profile {
    /// The namespace.
    pub namespace: String,
    /// Window length, s.
    pub window_s: f64,
    /// Camera frames published inside the window.
    pub frames: u64,
    /// The chain's hops.
    pub hops: Vec<Hop>,
    /// Origin (camera exposure) to each stage's publish, by stage.
    pub end_to_end: Vec<(String, Quantiles)>,
    /// Per node.
    pub nodes: Vec<NodeRow>,
    /// Mean IPC (publish → receive, the nodes' own measurement) summed over the hops whose
    /// consumer reports it, over the mean end to end up to the last of those hops; `None`
    /// when no node reported.
    pub ipc_share: Option<f64>,
    /// Hops counted in `ipc_share`.
    pub ipc_hops: Vec<String>,
    /// Messages the tool missed on chain topics (a hop's samples may be short by as many).
    pub lost_on_chain: u64,
}

fn index(name: &str) -> usize {
    topic_index(name).expect("chain topics are known")
}

/// The publish time of each chain stage for every frame (origin stamp) that reached it.
fn stage_times(records: &[Record]) -> Vec<HashMap<u64, u64>> {
    let mut stages: Vec<HashMap<u64, u64>> = vec![HashMap::new(); CHAIN.len()];
    let (depth, cloud, parts, affordance) = (
        index(DepthTopic::NAME),
        index(CloudTopic::NAME),
        index(PartsTopic::NAME),
        index(AffordanceTopic::NAME),
    );
    let (goal, status, setpoint) = (
        index(MotionGoalTopic::NAME),
        index(MotionStatusTopic::NAME),
        index(RobotSetpointTopic::NAME),
    );
    let mut goal_origin: HashMap<u64, u64> = HashMap::new();
    let mut setpoints: Vec<u64> = Vec::new();
    let mut ordered: Vec<&Record> = records.iter().collect();
    ordered.sort_by_key(|r| r.publish_ns);
    for r in ordered {
        let t = r.topic as usize;
        let stage = [depth, cloud, parts, affordance]
            .iter()
            .position(|&i| i == t);
        if let Some(s) = stage {
            stages[s].entry(r.origin_ns).or_insert(r.publish_ns);
        } else if t == goal {
            // A step's later goals (grasp, pull) carry the same frame: the first is the
            // decision.
            if let std::collections::hash_map::Entry::Vacant(e) = stages[4].entry(r.origin_ns) {
                e.insert(r.publish_ns);
                goal_origin.insert(r.key, r.origin_ns);
            }
        } else if t == status {
            // Statuses other than Running carry NO_KEY, which no goal has.
            if let Some(&origin) = goal_origin.get(&r.key) {
                stages[5].entry(origin).or_insert(r.publish_ns);
            }
        } else if t == setpoint {
            setpoints.push(r.publish_ns);
        }
    }
    let accepted: Vec<(u64, u64)> = stages[5].iter().map(|(&o, &p)| (o, p)).collect();
    for (origin, accepted_ns) in accepted {
        let first = setpoints.partition_point(|&p| p <= accepted_ns);
        if let Some(&p) = setpoints.get(first) {
            stages[6].insert(origin, p);
        }
    }
    stages
}

/// The driver's node, which exposes the frame and publishes `camera/depth`.
const DRIVER_TRACK: &str = "driver";

/// A Chrome / Perfetto trace (JSON object format) of a watch: one process per node, one
/// slice per hop of every camera frame that went through it (from the upstream message's
/// publish to the node's own publish, so receive, compute and publish), and flow arrows
/// (`cat` `frame`, id = the frame's origin stamp) that follow each frame from its exposure
/// through every process to the first setpoint after its goal was accepted. Slices of one
/// hop that overlap in time (a node working on a frame while the next waits) go to separate
/// lanes (threads), so every track nests as the viewers require. Built from the messages'
/// own stamps: no process writes a trace for it, nothing is read from logs.
pub fn chrome_trace(observed: &Observed) -> serde_json::Value {
    use serde_json::json;
    let stages = stage_times(&observed.records);
    let mut owners: Vec<&str> = vec![DRIVER_TRACK];
    for owner in HOP_OWNERS {
        if !owners.contains(&owner) {
            owners.push(owner);
        }
    }
    let pid_of = |node: &str| owners.iter().position(|&o| o == node).unwrap_or(0) + 1;
    let us = |ns: u64| ns as f64 / 1000.0;
    let mut events = Vec::new();
    for (i, node) in owners.iter().enumerate() {
        let real_pid = observed
            .health
            .get(*node)
            .and_then(|h| h.last())
            .map(|h| format!(" (pid {})", h.pid))
            .unwrap_or_default();
        events.push(json!({"ph": "M", "name": "process_name", "pid": i + 1,
            "args": {"name": format!("{node}{real_pid}")}}));
        events.push(
            json!({"ph": "M", "name": "process_sort_index", "pid": i + 1,
            "args": {"sort_index": i}}),
        );
    }
    // Segments of a frame's path: (node, name, start, end), the first the exposure-to-publish
    // of the camera frame, then one per hop.
    let mut frames: Vec<u64> = stages[0].keys().copied().collect();
    frames.sort_unstable();
    let mut segments: Vec<Vec<(usize, String, u64, u64)>> = Vec::new();
    for &origin in &frames {
        let mut path = vec![(
            0,
            format!("expose + capture → {}", CHAIN[0]),
            origin,
            stages[0][&origin],
        )];
        for hop in 0..HOP_OWNERS.len() {
            let (Some(&from), Some(&to)) = (stages[hop].get(&origin), stages[hop + 1].get(&origin))
            else {
                break;
            };
            path.push((
                pid_of(HOP_OWNERS[hop]) - 1,
                format!("{} → {}", CHAIN[hop], CHAIN[hop + 1]),
                from,
                to.max(from),
            ));
        }
        segments.push(path);
    }
    // Lanes: per (node, segment name), the end of the last slice in each lane.
    let mut lanes: HashMap<(usize, String), Vec<u64>> = HashMap::new();
    let mut next_tid: HashMap<usize, usize> = HashMap::new();
    let mut tids: HashMap<(usize, String, usize), usize> = HashMap::new();
    let mut placed: Vec<Vec<(usize, usize)>> = Vec::new();
    let mut order: Vec<(u64, usize, usize)> = Vec::new();
    for (f, path) in segments.iter().enumerate() {
        for (k, seg) in path.iter().enumerate() {
            order.push((seg.2, f, k));
        }
        placed.push(vec![(0, 0); path.len()]);
    }
    order.sort_unstable();
    for (_, f, k) in order {
        let (node, name, start, end) = &segments[f][k];
        let ends = lanes.entry((*node, name.clone())).or_default();
        let lane = match ends.iter().position(|&e| e <= *start) {
            Some(lane) => lane,
            None => {
                ends.push(0);
                ends.len() - 1
            }
        };
        ends[lane] = *end;
        let tid = *tids.entry((*node, name.clone(), lane)).or_insert_with(|| {
            let t = next_tid.entry(*node).or_insert(0);
            *t += 1;
            *t
        });
        placed[f][k] = (*node + 1, tid);
    }
    for ((node, name, lane), tid) in &tids {
        events.push(json!({"ph": "M", "name": "thread_name", "pid": node + 1, "tid": tid,
            "args": {"name": if *lane == 0 { name.clone() } else { format!("{name} ({})", lane + 1) }}}));
    }
    for (f, path) in segments.iter().enumerate() {
        let origin = frames[f];
        for (k, (_, name, start, end)) in path.iter().enumerate() {
            let (pid, tid) = placed[f][k];
            events.push(
                json!({"ph": "X", "name": name, "cat": "hop", "pid": pid, "tid": tid,
                "ts": us(*start), "dur": us(end - start).max(0.001),
                "args": {"origin_ns": origin, "latency_ms": (end - start) as f64 * 1e-6}}),
            );
            // The arrow leaves each slice at its end and enters the next at its start (its
            // upstream message's publish): the same instant, one process to the next.
            if k + 1 < path.len() {
                // Just inside the slice's end: a flow binds to the slice enclosing it.
                let leave = us(*start) + us(end - start) * 0.999;
                events.push(
                    json!({"ph": "s", "name": "frame", "cat": "frame", "id": origin,
                    "pid": pid, "tid": tid, "ts": leave}),
                );
                let (next_pid, next_tid) = placed[f][k + 1];
                events.push(
                    json!({"ph": "f", "bp": "e", "name": "frame", "cat": "frame",
                    "id": origin, "pid": next_pid, "tid": next_tid, "ts": us(path[k + 1].2)}),
                );
            }
        }
    }
    json!({"traceEvents": events, "displayTimeUnit": "ms",
        "otherData": {"namespace": observed.namespace, "frames": frames.len()}})
}

/// The profile of a watch.
pub fn profile(observed: &Observed) -> Profile {
    let stages = stage_times(&observed.records);
    let mut hops = Vec::new();
    for i in 0..CHAIN.len() - 1 {
        let mut h = histogram();
        for (origin, &from) in &stages[i] {
            if let Some(&to) = stages[i + 1].get(origin) {
                h.saturating_record(to.saturating_sub(from).max(1));
            }
        }
        hops.push(Hop {
            from: CHAIN[i].to_string(),
            to: CHAIN[i + 1].to_string(),
            node: HOP_OWNERS[i].to_string(),
            latency: Quantiles::of(&h),
        });
    }
    let end_to_end = stages
        .iter()
        .enumerate()
        .skip(1)
        .map(|(i, times)| {
            let mut h = histogram();
            for (&origin, &publish) in times {
                h.saturating_record(publish.saturating_sub(origin).max(1));
            }
            (CHAIN[i].to_string(), Quantiles::of(&h))
        })
        .collect::<Vec<_>>();

    let nodes = node_rows(observed);
    // IPC share: each hop whose consumer reports its receive latency, over the chain's mean
    // end to end up to the last such hop.
    let mut ipc_sum = 0.0;
    let mut ipc_hops = Vec::new();
    let mut last_stage = 0;
    for (i, owner) in HOP_OWNERS.iter().enumerate().take(4) {
        let input = CHAIN[i];
        if let Some(q) = nodes
            .iter()
            .find(|n| n.node == *owner)
            .and_then(|n| n.receive.get(input))
            .filter(|q| q.count > 0)
        {
            ipc_sum += q.mean_ns;
            ipc_hops.push(format!("{input} → {owner}"));
            last_stage = i + 1;
        }
    }
    let ipc_share = (last_stage > 0)
        .then(|| end_to_end[last_stage - 1].1)
        .filter(|q| q.mean_ns > 0.0)
        .map(|q| ipc_sum / q.mean_ns);
    // The topics the chain's stages are read from: the known ones up to the setpoints,
    // labels aside.
    let chain_topics = crate::topics::KNOWN_TOPICS[..=index(RobotSetpointTopic::NAME)]
        .iter()
        .filter(|&&t| t != LabelTopic::NAME);
    Profile {
        namespace: observed.namespace.clone(),
        window_s: observed.end_ns.saturating_sub(observed.start_ns) as f64 * 1e-9,
        frames: stages[0].len() as u64,
        hops,
        end_to_end,
        nodes,
        ipc_share,
        ipc_hops,
        lost_on_chain: chain_topics
            .filter_map(|t| observed.ports.get(*t))
            .map(|p| p.lost)
            .sum(),
    }
}

fn node_rows(observed: &Observed) -> Vec<NodeRow> {
    #[derive(Default)]
    struct Merged {
        compute: BTreeMap<String, Histogram<u64>>,
        receive: BTreeMap<String, Histogram<u64>>,
        intervals: usize,
    }
    let mut merged: BTreeMap<String, Merged> = BTreeMap::new();
    for s in &observed.stats {
        let m = merged.entry(s.node.clone()).or_default();
        m.intervals += 1;
        for stage in &s.stages {
            let into = match stage.kind {
                StageKind::Compute => &mut m.compute,
                StageKind::Receive => &mut m.receive,
            };
            // Same bounds everywhere (the kit's histogram), so adding cannot fail but for a
            // foreign node's wider one: that one is skipped, not guessed at.
            let _ = into
                .entry(stage.topic.clone())
                .or_insert_with(histogram)
                .add(&stage.histogram);
        }
    }
    let mut names: Vec<String> = merged.keys().cloned().collect();
    for node in observed.health.keys() {
        if !merged.contains_key(node) {
            names.push(node.clone());
        }
    }
    names.sort();
    names
        .into_iter()
        .map(|node| {
            let m = merged.remove(&node).unwrap_or_default();
            let deadline_misses = observed.health.get(&node).map_or(0, |reports| {
                let first = reports.first().map_or(0, |r| r.deadline_misses);
                let last = reports.iter().map(|r| r.deadline_misses).max().unwrap_or(0);
                // The first report inside the window already counts misses from before it,
                // unless it is itself one.
                last - first + reports.first().is_some_and(|r| r.deadline_miss) as u64
            });
            NodeRow {
                node,
                compute: m
                    .compute
                    .iter()
                    .map(|(k, h)| (k.clone(), Quantiles::of(h)))
                    .collect(),
                receive: m
                    .receive
                    .iter()
                    .map(|(k, h)| (k.clone(), Quantiles::of(h)))
                    .collect(),
                deadline_misses,
                intervals: m.intervals,
            }
        })
        .collect()
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

fn quantile_cells(q: &Quantiles) -> String {
    if q.count == 0 {
        return format!("{:>6} {:>9} {:>9} {:>9} {:>9}", 0, "–", "–", "–", "–");
    }
    format!(
        "{:>6} {:>9.3} {:>9.3} {:>9.3} {:>9.3}",
        q.count,
        ms(q.summary.p50_ns),
        ms(q.summary.p99_ns),
        ms(q.summary.p999_ns),
        ms(q.summary.max_ns)
    )
}

impl std::fmt::Display for Profile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let head = format!(
            "{:>6} {:>9} {:>9} {:>9} {:>9}",
            "n", "p50 ms", "p99 ms", "p99.9 ms", "max ms"
        );
        writeln!(
            f,
            "profile of {} over {:.1} s: {} camera frames",
            self.namespace, self.window_s, self.frames
        )?;
        writeln!(f, "\nhops (publish → next publish, same camera frame):")?;
        writeln!(f, "  {:<72} {head}", "hop")?;
        for hop in &self.hops {
            let name = format!("{} → {} [{}]", hop.from, hop.to, hop.node);
            writeln!(f, "  {name:<72} {}", quantile_cells(&hop.latency))?;
        }
        writeln!(f, "\nend to end (camera exposure → publish):")?;
        for (stage, q) in &self.end_to_end {
            writeln!(f, "  {stage:<72} {}", quantile_cells(q))?;
        }
        writeln!(
            f,
            "\nnodes (their own histograms, merged over report intervals):"
        )?;
        for n in &self.nodes {
            writeln!(
                f,
                "  {} ({} intervals, {} deadline misses in the window)",
                n.node, n.intervals, n.deadline_misses
            )?;
            for (topic, q) in &n.receive {
                writeln!(
                    f,
                    "    {:<70} {}",
                    format!("receive {topic} (transport + queueing)"),
                    quantile_cells(q)
                )?;
            }
            for (topic, q) in &n.compute {
                writeln!(
                    f,
                    "    {:<70} {}",
                    format!("compute → {topic}"),
                    quantile_cells(q)
                )?;
            }
        }
        match self.ipc_share {
            Some(share) => writeln!(
                f,
                "\nIPC share of the chain: {:.3} % (mean publish → receive, queueing included, of {}, over the mean end to end)",
                share * 100.0,
                self.ipc_hops.join(", ")
            )?,
            None => writeln!(
                f,
                "\nIPC share of the chain: no node reported its receive latency"
            )?,
        }
        if self.lost_on_chain > 0 {
            writeln!(
                f,
                "the profiler's subscribers missed {} chain messages (queue overflow): counts may be short",
                self.lost_on_chain
            )?;
        }
        Ok(())
    }
}

/// Prints topic rows as a table.
pub fn format_topics(namespace: &str, window_s: f64, rows: &[TopicRow]) -> String {
    let mut out = format!("topics of {namespace} over {window_s:.1} s:\n");
    out += &format!(
        "  {:<24} {:>4} {:>4} {:>8} {:>10} {:>12} {:>11} {:>6} {:>7}\n",
        "topic", "pub", "sub", "msgs", "rate Hz", "mean bytes", "MB/s", "lost", "invalid"
    );
    for r in rows {
        out += &format!(
            "  {:<24} {:>4} {:>4} {:>8} {:>10.1} {:>12.0} {:>11.3} {:>6} {:>7}\n",
            r.topic,
            r.publishers,
            r.subscribers,
            r.messages,
            r.rate_hz,
            r.mean_bytes,
            r.bandwidth_bytes_per_s / 1e6,
            r.lost,
            r.invalid
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topics::NO_KEY;
    use crate::watch::{NodeHealth, NodeStats, TopicPorts};
    use parta_runtime::stats::DecodedStage;

    const MS: u64 = 1_000_000;

    /// Equal within the histograms' 3 significant digits.
    fn assert_near(recorded: u64, expected: u64) {
        let error = recorded.abs_diff(expected) as f64 / expected as f64;
        assert!(error < 1e-3, "{recorded} recorded, {expected} expected");
    }

    fn rec(topic: &str, origin: u64, publish: u64, key: u64) -> Record {
        Record {
            topic: topic_index(topic).unwrap() as u8,
            sequence: 0,
            origin_ns: origin,
            publish_ns: publish,
            receive_ns: publish + 10,
            bytes: 100,
            key,
        }
    }

    /// Two frames through the whole chain, the second one decided on; a later goal of the
    /// same step and unrelated setpoints around.
    fn observed() -> Observed {
        let (o1, o2) = (1_000 * MS, 1_100 * MS);
        let records = vec![
            rec(DepthTopic::NAME, o1, o1 + MS, NO_KEY),
            rec(CloudTopic::NAME, o1, o1 + 4 * MS, NO_KEY),
            rec(PartsTopic::NAME, o1, o1 + 20 * MS, NO_KEY),
            rec(AffordanceTopic::NAME, o1, o1 + 22 * MS, NO_KEY),
            rec(DepthTopic::NAME, o2, o2 + 2 * MS, NO_KEY),
            rec(CloudTopic::NAME, o2, o2 + 7 * MS, NO_KEY),
            rec(PartsTopic::NAME, o2, o2 + 37 * MS, NO_KEY),
            rec(AffordanceTopic::NAME, o2, o2 + 40 * MS, NO_KEY),
            rec(RobotSetpointTopic::NAME, 5, o2 + 41 * MS, NO_KEY),
            rec(MotionGoalTopic::NAME, o2, o2 + 50 * MS, 3),
            rec(MotionStatusTopic::NAME, o2, o2 + 51 * MS, NO_KEY),
            rec(MotionStatusTopic::NAME, o2, o2 + 52 * MS, 3),
            rec(MotionStatusTopic::NAME, o2, o2 + 60 * MS, 3),
            rec(RobotSetpointTopic::NAME, 6, o2 + 52 * MS, NO_KEY),
            rec(RobotSetpointTopic::NAME, 7, o2 + 55 * MS, NO_KEY),
            rec(RobotSetpointTopic::NAME, 8, o2 + 56 * MS, NO_KEY),
            // The step's next goal: same frame, later; not a decision.
            rec(MotionGoalTopic::NAME, o2, o2 + 900 * MS, 4),
            rec(MotionStatusTopic::NAME, o2, o2 + 901 * MS, 4),
        ];
        let mut ports = BTreeMap::new();
        ports.insert(
            DepthTopic::NAME.to_string(),
            TopicPorts {
                publishers: 1,
                subscribers: 2,
                lost: 0,
                invalid: 0,
            },
        );
        ports.insert(
            RobotSetpointTopic::NAME.to_string(),
            TopicPorts {
                publishers: 1,
                subscribers: 2,
                lost: 2,
                invalid: 1,
            },
        );
        Observed {
            namespace: "ns".into(),
            start_ns: o1,
            end_ns: o1 + 2_000 * MS,
            records,
            ports,
            ..Default::default()
        }
    }

    fn hop<'p>(p: &'p Profile, from: &str) -> &'p Hop {
        p.hops.iter().find(|h| h.from == from).unwrap()
    }

    #[test]
    fn hops_follow_one_frame_through_the_chain() {
        let p = profile(&observed());
        assert_eq!(p.frames, 2);
        let sensor = hop(&p, DepthTopic::NAME);
        assert_eq!(sensor.node, "sensor");
        assert_eq!(sensor.latency.count, 2);
        // 3 ms and 5 ms: hdrhistogram keeps 3 significant digits.
        assert_near(sensor.latency.summary.max_ns, 5 * MS);
        assert!((sensor.latency.mean_ns - 4.0 * MS as f64).abs() < 1e4);
        let segmenter = hop(&p, CloudTopic::NAME);
        assert_near(segmenter.latency.summary.max_ns, 30 * MS);
        let policy = hop(&p, AffordanceTopic::NAME);
        assert_eq!(policy.node, "policy");
        assert_eq!(policy.latency.count, 1, "only the frame decided on");
        assert_near(policy.latency.summary.max_ns, 10 * MS);
        let accept = hop(&p, MotionGoalTopic::NAME);
        assert_eq!(accept.latency.count, 1);
        assert_near(accept.latency.summary.max_ns, 2 * MS);
        let first_setpoint = hop(&p, CHAIN[5]);
        assert_eq!(first_setpoint.latency.count, 1);
        // The first setpoint after the acceptance (55 ms), not the one at the same instant.
        assert_near(first_setpoint.latency.summary.max_ns, 3 * MS);
        let e2e: BTreeMap<_, _> = p.end_to_end.iter().cloned().collect();
        assert_eq!(e2e[AffordanceTopic::NAME].count, 2);
        assert_near(e2e[CHAIN[6]].summary.max_ns, 55 * MS);
        assert_near(e2e[MotionGoalTopic::NAME].summary.max_ns, 50 * MS);
        assert_eq!(p.lost_on_chain, 2);
        assert_eq!(p.ipc_share, None);
        assert!((p.window_s - 2.0).abs() < 1e-9, "{}", p.window_s);
        let text = p.to_string();
        assert!(
            text.contains("perception/cloud → perception/parts [segmenter]"),
            "{text}"
        );
        assert!(text.contains("missed 2 chain messages"), "{text}");
    }

    /// The events of `trace` of phase `ph`.
    fn phase<'a>(trace: &'a serde_json::Value, ph: &str) -> Vec<&'a serde_json::Value> {
        trace["traceEvents"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["ph"] == ph)
            .collect()
    }

    #[test]
    fn the_trace_follows_each_frame_through_every_process_with_one_flow_id() {
        let trace = chrome_trace(&observed());
        let slices = phase(&trace, "X");
        // Frame 1: capture, sensor, segmenter, affordance (no decision on it); frame 2 the
        // whole chain: capture, four hops, the goal's acceptance and the first setpoint.
        assert_eq!(slices.len(), 4 + 7);
        let o2 = 1_100 * MS;
        let path: Vec<(&str, f64, f64)> = slices
            .iter()
            .filter(|e| e["args"]["origin_ns"] == o2)
            .map(|e| {
                (
                    e["name"].as_str().unwrap(),
                    e["ts"].as_f64().unwrap(),
                    e["dur"].as_f64().unwrap(),
                )
            })
            .collect();
        let us = |ms: u64| (o2 + ms * MS) as f64 / 1000.0;
        assert_eq!(path.len(), 7);
        assert_eq!(path[0], ("expose + capture → camera/depth", us(0), 2_000.0));
        assert_eq!(path[1], ("camera/depth → perception/cloud", us(2), 5_000.0));
        assert_eq!(path[4].0, "perception/affordance → motion/goal");
        assert_eq!((path[4].1, path[4].2), (us(40), 10_000.0));
        assert_eq!(
            (path[6].1, path[6].2),
            (us(52), 3_000.0),
            "the first setpoint after"
        );
        // Each node is a process; the hops run on the owners' tracks.
        let process = |name: &str| {
            phase(&trace, "M")
                .iter()
                .find(|e| e["name"] == "process_name" && e["args"]["name"] == name)
                .map(|e| e["pid"].clone())
                .unwrap_or_else(|| panic!("no process {name}"))
        };
        let on = |hop: usize| {
            slices
                .iter()
                .filter(|e| e["args"]["origin_ns"] == o2)
                .nth(hop)
                .unwrap()["pid"]
                .clone()
        };
        assert_eq!(on(0), process("driver"));
        assert_eq!(on(1), process("sensor"));
        assert_eq!(on(4), process("policy"));
        assert_eq!(on(5), process("trajectory"));
        assert_eq!(on(6), process("trajectory"));
        assert_ne!(process("sensor"), process("segmenter"));
        // Flows: one arrow per hop boundary, each start inside its slice and each finish at
        // the start of a slice on its track, all with the frame's origin as the id.
        let starts = phase(&trace, "s");
        let finishes = phase(&trace, "f");
        assert_eq!((starts.len(), finishes.len()), (3 + 6, 3 + 6));
        for (s, f) in starts.iter().zip(&finishes) {
            assert_eq!(s["id"], f["id"]);
            assert_eq!(f["bp"], "e");
            let inside = |e: &&&serde_json::Value, ts: f64, strict_end: bool| {
                e["pid"] == s["pid"] && e["tid"] == s["tid"] && {
                    let (t0, d) = (e["ts"].as_f64().unwrap(), e["dur"].as_f64().unwrap());
                    ts >= t0
                        && if strict_end {
                            ts < t0 + d
                        } else {
                            ts <= t0 + d
                        }
                }
            };
            let ts = s["ts"].as_f64().unwrap();
            assert!(slices.iter().any(|e| inside(&e, ts, true)), "{s}");
            let ft = f["ts"].as_f64().unwrap();
            assert!(
                slices.iter().any(|e| e["pid"] == f["pid"]
                    && e["tid"] == f["tid"]
                    && e["ts"].as_f64() == Some(ft)),
                "{f}"
            );
        }
        assert!(
            starts
                .iter()
                .all(|s| s["id"] == 1_000 * MS || s["id"] == o2)
        );
        assert_eq!(trace["otherData"]["frames"], 2);
    }

    #[test]
    fn overlapping_slices_of_one_hop_go_to_separate_lanes() {
        let (o1, o2) = (1_000 * MS, 1_005 * MS);
        let o = Observed {
            records: vec![
                rec(DepthTopic::NAME, o1, o1 + MS, NO_KEY),
                rec(DepthTopic::NAME, o2, o2 + MS, NO_KEY),
                rec(CloudTopic::NAME, o2, o2 + 10 * MS, NO_KEY),
                rec(CloudTopic::NAME, o1, o1 + 30 * MS, NO_KEY),
            ],
            ..Default::default()
        };
        let trace = chrome_trace(&o);
        let sensor: Vec<_> = phase(&trace, "X")
            .into_iter()
            .filter(|e| e["name"] == "camera/depth → perception/cloud")
            .collect();
        assert_eq!(sensor.len(), 2);
        assert_eq!(sensor[0]["pid"], sensor[1]["pid"]);
        assert_ne!(
            sensor[0]["tid"], sensor[1]["tid"],
            "[1, 30] and [6, 15] ms overlap"
        );
        assert!(phase(&trace, "M").iter().any(|e| e["name"] == "thread_name"
            && e["args"]["name"] == "camera/depth → perception/cloud (2)"));
    }

    #[test]
    fn nodes_merge_their_intervals_and_give_the_ipc_share() {
        let mut o = observed();
        let hist = |values: &[u64]| {
            let mut h = histogram();
            for &v in values {
                h.record(v).unwrap();
            }
            h
        };
        let stats = |receive: &[u64], compute: &[u64]| NodeStats {
            node: "sensor".into(),
            pid: 1,
            interval_start_ns: 0,
            interval_end_ns: 1,
            stages: vec![
                DecodedStage {
                    kind: StageKind::Compute,
                    topic: CloudTopic::NAME.into(),
                    histogram: hist(compute),
                },
                DecodedStage {
                    kind: StageKind::Receive,
                    topic: DepthTopic::NAME.into(),
                    histogram: hist(receive),
                },
            ],
        };
        o.stats.push(stats(&[100_000], &[2 * MS]));
        o.stats.push(stats(&[300_000], &[4 * MS]));
        let health = |misses: u64, deadline_miss: bool| NodeHealth {
            pid: 1,
            publish_ns: 0,
            deadline_misses: misses,
            invalid_messages: 0,
            heap_live_bytes: 0,
            deadline_miss,
        };
        o.health.insert(
            "sensor".into(),
            vec![health(5, false), health(6, true), health(7, true)],
        );
        o.health
            .insert("policy".into(), vec![health(1, true), health(1, false)]);
        // A node that received nothing on its input in the window adds no hop to the share.
        let mut idle = stats(&[], &[]);
        idle.node = "segmenter".into();
        idle.stages[1].topic = CloudTopic::NAME.into();
        o.stats.push(idle);
        let p = profile(&o);
        let sensor = p.nodes.iter().find(|n| n.node == "sensor").unwrap();
        assert_eq!(sensor.intervals, 2);
        assert_eq!(sensor.receive[DepthTopic::NAME].count, 2);
        assert_near(sensor.compute[CloudTopic::NAME].summary.max_ns, 4 * MS);
        assert_eq!(sensor.deadline_misses, 2);
        let policy = p.nodes.iter().find(|n| n.node == "policy").unwrap();
        assert_eq!(policy.intervals, 0);
        assert_eq!(policy.deadline_misses, 1);
        // Mean receive 0.2 ms over the mean end to end to the cloud (4 ms and 7 ms).
        let share = p.ipc_share.unwrap();
        assert!((share - 0.2 / 5.5).abs() < 1e-3, "{share}");
        assert_eq!(p.ipc_hops, vec![format!("{} → sensor", DepthTopic::NAME)]);

        // Receive stats but no frame through the chain: no share (not a division by zero).
        let mut no_frames = o.clone();
        no_frames.records.clear();
        assert_eq!(profile(&no_frames).ipc_share, None);
    }

    #[test]
    fn topic_rows_give_rates_over_the_window() {
        let rows = topic_rows(&observed());
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].topic, DepthTopic::NAME, "chain order");
        assert_eq!(rows[0].messages, 2);
        assert!((rows[0].rate_hz - 1.0).abs() < 1e-9);
        assert!((rows[0].mean_bytes - 100.0).abs() < 1e-9);
        assert!((rows[0].bandwidth_bytes_per_s - 100.0).abs() < 1e-9);
        let setpoints = &rows[1];
        assert_eq!(setpoints.messages, 6, "4 received + 2 missed");
        assert!((setpoints.rate_hz - 3.0).abs() < 1e-9);
        assert!((setpoints.mean_bytes - 100.0).abs() < 1e-9);
        assert!((setpoints.bandwidth_bytes_per_s - 300.0).abs() < 1e-9);
        assert_eq!((setpoints.lost, setpoints.invalid), (2, 1));
        let text = format_topics("ns", 2.0, &rows);
        assert!(text.contains("robot/setpoint"), "{text}");
        let empty = Observed {
            ports: observed().ports,
            ..Default::default()
        };
        assert!(
            topic_rows(&empty)
                .iter()
                .all(|r| r.rate_hz == 0.0 && r.mean_bytes == 0.0 && r.bandwidth_bytes_per_s == 0.0)
        );
    }
}
