//! `parta driver-check`: the driver contract (`docs/driver-contract.md`) checked from outside,
//! on a running driver and nothing else of the graph, the way a conformance suite checks a
//! device driver.
//!
//! [`observe`] joins the driver's namespace as a peer: it watches `camera/depth`,
//! `camera/labels`, `robot/state` and `health` for a window, then (when the driver follows
//! `robot/setpoint`) sends a smooth move of the gripper, holds the end of it, and stops
//! sending. [`judge`] turns what it saw into one verdict per [`Rule`]; it is a pure function,
//! so each rule is tested on observations that break it, and [`check`] does both.
//!
//! The move is what the trajectory process would send: in realtime a setpoint every
//! [`CheckOptions::setpoint_period`]; in lockstep one setpoint per new `robot/state`, paced by
//! the driver's own time, so a lockstep driver is checked without any wall-clock rate.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use parta_runtime::{ReceiveError, Runtime, Subscriber, now_ns};
use parta_schemas::topics::{
    DepthTopic, HealthTopic, LabelTopic, RobotSetpointTopic, RobotStateTopic,
};
use parta_schemas::{
    GraphClock, HealthKind, PlainHeader, RobotSetpoint, RobotState, Stamped, Topic,
    ValidationError, name_from_wire,
};

use crate::IntrospectError;

/// What the check expects of a driver, and how it moves it.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckOptions {
    /// The driver's node name: its `health` reports are looked for under it.
    pub driver_node: String,
    /// The graph's clock.
    pub clock: GraphClock,
    /// How long to wait for the driver's publishers.
    pub service_timeout: Duration,
    /// The passive window at the start, where rates are measured.
    pub observe: Duration,
    /// Realtime: the slowest acceptable camera.
    pub min_camera_hz: f64,
    /// Realtime: the slowest acceptable `robot/state` (the trajectory brakes after
    /// 100 ms without one).
    pub min_state_hz: f64,
    /// Lockstep, idle: the slowest acceptable `robot/state` heartbeat.
    pub min_heartbeat_hz: f64,
    /// The newest message may be at most this old when it arrives (receive − origin stamp).
    pub max_age: Duration,
    /// The move, world frame, m (from the gripper's first measured position).
    pub displacement_m: [f64; 3],
    /// Its speed, m/s (a smooth ramp, no faster than this on average).
    pub speed_m_s: f64,
    /// How far the gripper may end from the setpoint, m.
    pub tolerance_m: f64,
    /// After the ramp, how long the gripper has to get there (driver time in lockstep).
    pub settle: Duration,
    /// Realtime: how often a setpoint goes out.
    pub setpoint_period: Duration,
    /// Lockstep: how long one setpoint may wait for its `robot/state`.
    pub answer_timeout: Duration,
    /// How long the check watches after it stopped sending.
    pub hold: Duration,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            driver_node: "sim".into(),
            clock: GraphClock::Realtime,
            service_timeout: Duration::from_secs(30),
            observe: Duration::from_secs(2),
            min_camera_hz: 2.0,
            min_state_hz: 50.0,
            min_heartbeat_hz: 1.0,
            max_age: Duration::from_secs(1),
            displacement_m: [0.0, 0.0, 0.03],
            speed_m_s: 0.05,
            tolerance_m: 0.01,
            settle: Duration::from_secs(2),
            setpoint_period: Duration::from_millis(2),
            answer_timeout: Duration::from_secs(2),
            hold: Duration::from_secs(1),
        }
    }
}

/// One rule of the driver contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rule {
    /// `camera/depth` and `robot/state` have a live publisher; the driver reports on `health`.
    Services,
    /// Every message speaks this build's schema version.
    SchemaVersion,
    /// Every message passes its topic's validation (sizes, finite values, intrinsics).
    Payload,
    /// Frames and states come often enough.
    Rates,
    /// Origin stamps are `CLOCK_MONOTONIC`, in order and fresh; driver times never go back;
    /// each label frame belongs to a depth frame.
    Stamps,
    /// `robot/state` follows a move sent on `robot/setpoint`.
    FollowsSetpoints,
    /// When setpoints stop, the gripper holds, states keep coming, and (realtime) the driver
    /// reports the stop on `health`.
    HoldsWhenSetpointsStop,
}

impl Rule {
    /// Every rule, in the order they are checked.
    pub const ALL: [Rule; 7] = [
        Rule::Services,
        Rule::SchemaVersion,
        Rule::Payload,
        Rule::Rates,
        Rule::Stamps,
        Rule::FollowsSetpoints,
        Rule::HoldsWhenSetpointsStop,
    ];

    /// The rule's name, as printed.
    pub fn name(self) -> &'static str {
        match self {
            Rule::Services => "services",
            Rule::SchemaVersion => "schema-version",
            Rule::Payload => "payload",
            Rule::Rates => "rates",
            Rule::Stamps => "stamps",
            Rule::FollowsSetpoints => "follows-setpoints",
            Rule::HoldsWhenSetpointsStop => "holds-when-setpoints-stop",
        }
    }
}

/// A rule's outcome, with what was measured or why it failed.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "verdict", content = "detail", rename_all = "lowercase")]
pub enum Verdict {
    /// The driver keeps the rule.
    Holds(String),
    /// It breaks it.
    Fails(String),
    /// The rule does not apply to this driver.
    Skipped(String),
}

/// One rule's result.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RuleResult {
    /// The rule.
    pub rule: Rule,
    /// Its verdict.
    #[serde(flatten)]
    pub verdict: Verdict,
}

/// Every rule's result.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Report {
    /// One per [`Rule::ALL`], in that order.
    pub results: Vec<RuleResult>,
}

impl Report {
    /// Whether no rule fails.
    pub fn passed(&self) -> bool {
        !self
            .results
            .iter()
            .any(|r| matches!(r.verdict, Verdict::Fails(_)))
    }

    /// The verdict on `rule`.
    pub fn verdict(&self, rule: Rule) -> &Verdict {
        &self
            .results
            .iter()
            .find(|r| r.rule == rule)
            .expect("every rule is judged")
            .verdict
    }
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for r in &self.results {
            let (word, detail) = match &r.verdict {
                Verdict::Holds(d) => ("ok", d),
                Verdict::Fails(d) => ("FAIL", d),
                Verdict::Skipped(d) => ("skip", d),
            };
            writeln!(f, "{word:<5} {:<26} {detail}", r.rule.name())?;
        }
        let failed = self
            .results
            .iter()
            .filter(|r| matches!(r.verdict, Verdict::Fails(_)))
            .count();
        if failed == 0 {
            writeln!(f, "the driver keeps the contract")
        } else {
            writeln!(f, "{failed} rule(s) broken")
        }
    }
}

/// Which stream a message came on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// `camera/depth`.
    Depth,
    /// `camera/labels`.
    Labels,
    /// `robot/state`.
    State,
}

impl Stream {
    fn topic(self) -> &'static str {
        match self {
            Stream::Depth => DepthTopic::NAME,
            Stream::Labels => LabelTopic::NAME,
            Stream::State => RobotStateTopic::NAME,
        }
    }
}

/// The part of the check a message arrived in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The passive window.
    Observe,
    /// The move.
    Follow,
    /// After the last setpoint.
    Hold,
}

/// One valid message as the check received it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seen {
    /// Its stream.
    pub stream: Stream,
    /// When it came.
    pub phase: Phase,
    /// Its publisher's sequence number.
    pub sequence: u64,
    /// Origin stamp (ns).
    pub origin_ns: u64,
    /// Publish stamp (ns).
    pub publish_ns: u64,
    /// When the check took it (ns, `CLOCK_MONOTONIC`).
    pub receive_ns: u64,
    /// The driver time it shows (`sim_time_ns` of a frame, `driver_time_ns` of a state; 0
    /// for labels).
    pub driver_time_ns: u64,
    /// A state's palm position (zero otherwise).
    pub position: [f64; 3],
}

/// What the move did.
#[derive(Debug, Clone, PartialEq)]
pub struct FollowRun {
    /// The palm position the move started from.
    pub start: [f64; 3],
    /// Where it ended (the last setpoint).
    pub target: [f64; 3],
    /// Setpoints sent.
    pub setpoints: usize,
    /// Lockstep: the first setpoint (0-based) no new `robot/state` answered in time.
    pub unanswered: Option<usize>,
    /// Driver time (lockstep) or check time (realtime), ns, at which the ramp ended.
    pub ramp_end_ns: u64,
    /// The first time after the ramp's end at which the palm was within tolerance.
    pub reached_ns: Option<u64>,
    /// Distance of the last state to the target, m.
    pub final_error_m: f64,
}

/// What the check saw.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// The graph's clock.
    pub clock: GraphClock,
    /// When the check began (ns).
    pub start_ns: u64,
    /// The passive window (ns).
    pub observe_window: (u64, u64),
    /// Topics the driver must publish that had no live publisher in time.
    pub missing_publishers: Vec<&'static str>,
    /// Whether anything subscribes to `robot/setpoint` (the driver follows setpoints).
    pub setpoint_subscribed: bool,
    /// `health` reports from the driver's node.
    pub driver_health_reports: usize,
    /// Receive times of the driver's `robot/setpoint` deadline-miss reports.
    pub setpoint_stop_reports: Vec<u64>,
    /// Valid messages, in receive order.
    pub seen: Vec<Seen>,
    /// Messages their topic refused.
    pub invalid: Vec<(&'static str, ValidationError)>,
    /// The move, when there was one.
    pub follow: Option<FollowRun>,
    /// When the check stopped sending, and when it stopped watching (ns).
    pub hold_window: Option<(u64, u64)>,
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn judge_services(o: &Observation, options: &CheckOptions) -> Verdict {
    if !o.missing_publishers.is_empty() {
        return Verdict::Fails(format!(
            "no live publisher on {} after {:.0} s",
            o.missing_publishers.join(", "),
            options.service_timeout.as_secs_f64()
        ));
    }
    if o.driver_health_reports == 0 {
        return Verdict::Fails(format!(
            "node {:?} published nothing on health (a driver beats at least once a second)",
            options.driver_node
        ));
    }
    let labels = o.seen.iter().any(|s| s.stream == Stream::Labels);
    Verdict::Holds(format!(
        "camera/depth{}, robot/state; {} health reports from {:?}; robot/setpoint {}",
        if labels { ", camera/labels" } else { "" },
        o.driver_health_reports,
        options.driver_node,
        if o.setpoint_subscribed {
            "followed"
        } else {
            "not subscribed (a sensor-only driver)"
        }
    ))
}

fn judge_schema(o: &Observation) -> Verdict {
    let wrong: Vec<_> = o
        .invalid
        .iter()
        .filter(|(_, e)| matches!(e, ValidationError::SchemaVersion { .. }))
        .collect();
    match wrong.first() {
        Some((_, e)) => Verdict::Fails(format!("{e} ({} messages)", wrong.len())),
        None => Verdict::Holds(format!(
            "{} messages, all schema version {}",
            o.seen.len(),
            parta_schemas::SCHEMA_VERSION
        )),
    }
}

fn judge_payload(o: &Observation) -> Verdict {
    let bad: Vec<_> = o
        .invalid
        .iter()
        .filter(|(_, e)| !matches!(e, ValidationError::SchemaVersion { .. }))
        .collect();
    match bad.first() {
        Some((_, e)) => Verdict::Fails(format!("{e} ({} messages refused)", bad.len())),
        None => Verdict::Holds(format!("{} messages valid", o.seen.len())),
    }
}

fn judge_rates(o: &Observation, options: &CheckOptions) -> Verdict {
    let (start, end) = o.observe_window;
    let window_s = end.saturating_sub(start) as f64 * 1e-9;
    if window_s <= 0.0 {
        return Verdict::Fails("no observation window".into());
    }
    let count = |stream| {
        o.seen
            .iter()
            .filter(|s| s.stream == stream && s.phase == Phase::Observe)
            .count()
    };
    let camera_hz = count(Stream::Depth) as f64 / window_s;
    let state_hz = count(Stream::State) as f64 / window_s;
    let (min_camera, min_state, what) = match o.clock {
        GraphClock::Realtime => (options.min_camera_hz, options.min_state_hz, "realtime"),
        // Idle in lockstep: the heartbeat repeats the state, and the first frame until the
        // first step.
        GraphClock::Lockstep => (
            options.min_heartbeat_hz,
            options.min_heartbeat_hz,
            "lockstep, idle",
        ),
    };
    let mut short = Vec::new();
    if camera_hz < min_camera {
        short.push(format!(
            "camera/depth {camera_hz:.1} Hz (at least {min_camera} Hz)"
        ));
    }
    if state_hz < min_state {
        short.push(format!(
            "robot/state {state_hz:.1} Hz (at least {min_state} Hz)"
        ));
    }
    if short.is_empty() {
        Verdict::Holds(format!(
            "{what}: camera/depth {camera_hz:.1} Hz, robot/state {state_hz:.1} Hz over {window_s:.1} s"
        ))
    } else {
        Verdict::Fails(format!("{what}: {} over {window_s:.1} s", short.join(", ")))
    }
}

fn judge_stamps(o: &Observation, options: &CheckOptions) -> Verdict {
    let max_age_ns = options.max_age.as_nanos() as u64;
    for stream in [Stream::Depth, Stream::Labels, Stream::State] {
        let topic = stream.topic();
        let mut previous: Option<&Seen> = None;
        for s in o.seen.iter().filter(|s| s.stream == stream) {
            if s.origin_ns > s.publish_ns || s.publish_ns > s.receive_ns {
                return Verdict::Fails(format!(
                    "{topic} #{}: origin {} ns, publish {} ns, received {} ns: out of order \
                     (stamps must be CLOCK_MONOTONIC, taken before publishing)",
                    s.sequence, s.origin_ns, s.publish_ns, s.receive_ns
                ));
            }
            let age = s.receive_ns - s.origin_ns;
            if age > max_age_ns {
                return Verdict::Fails(format!(
                    "{topic} #{}: its origin stamp is {:.3} s old when it arrives (at most \
                     {:.3} s; a device clock instead of CLOCK_MONOTONIC?)",
                    s.sequence,
                    age as f64 * 1e-9,
                    options.max_age.as_secs_f64()
                ));
            }
            if let Some(p) = previous {
                if s.origin_ns < p.origin_ns {
                    return Verdict::Fails(format!(
                        "{topic} #{}: origin stamp {} ns before the previous message's {} ns",
                        s.sequence, s.origin_ns, p.origin_ns
                    ));
                }
                if s.driver_time_ns < p.driver_time_ns {
                    return Verdict::Fails(format!(
                        "{topic} #{}: driver time {} ns went back from {} ns",
                        s.sequence, s.driver_time_ns, p.driver_time_ns
                    ));
                }
            }
            previous = Some(s);
        }
    }
    let depth_origins: std::collections::BTreeSet<u64> = o
        .seen
        .iter()
        .filter(|s| s.stream == Stream::Depth)
        .map(|s| s.origin_ns)
        .collect();
    let newest_depth = depth_origins.last().copied().unwrap_or(0);
    // Labels go out first: the last label frame's depth frame may not have been taken yet.
    if let Some(orphan) = o.seen.iter().find(|s| {
        s.stream == Stream::Labels
            && s.origin_ns <= newest_depth
            && !depth_origins.contains(&s.origin_ns)
    }) {
        return Verdict::Fails(format!(
            "camera/labels #{}: no camera/depth frame has its origin stamp {} ns",
            orphan.sequence, orphan.origin_ns
        ));
    }
    let ages: Vec<u64> = o
        .seen
        .iter()
        .filter(|s| s.stream == Stream::Depth)
        .map(|s| s.receive_ns - s.origin_ns)
        .collect();
    let worst = ages.iter().max().copied().unwrap_or(0);
    Verdict::Holds(format!(
        "{} messages in order on CLOCK_MONOTONIC; frames at most {:.1} ms old on arrival",
        o.seen.len(),
        worst as f64 * 1e-6
    ))
}

fn judge_follow(o: &Observation, options: &CheckOptions) -> Verdict {
    if !o.setpoint_subscribed {
        return Verdict::Skipped(
            "nothing subscribes to robot/setpoint: a sensor-only driver (a recording, a camera)"
                .into(),
        );
    }
    let Some(f) = &o.follow else {
        return Verdict::Fails("no robot/state to start a move from".into());
    };
    let moved = distance(f.start, f.target);
    if let Some(i) = f.unanswered {
        return Verdict::Fails(format!(
            "setpoint {} of {} was not answered by a new robot/state within {:.1} s \
             (lockstep: one state, of a later driver time, per setpoint)",
            i + 1,
            f.setpoints,
            options.answer_timeout.as_secs_f64()
        ));
    }
    if f.final_error_m > options.tolerance_m {
        return Verdict::Fails(format!(
            "a {:.1} cm move: robot/state ended {:.2} cm from the setpoint (tolerance {:.2} cm) \
             {:.1} s after the ramp",
            moved * 100.0,
            f.final_error_m * 100.0,
            options.tolerance_m * 100.0,
            options.settle.as_secs_f64()
        ));
    }
    let reached = f
        .reached_ns
        .map(|t| format!("{:.2} s", t.saturating_sub(f.ramp_end_ns) as f64 * 1e-9))
        .unwrap_or_else(|| "–".into());
    Verdict::Holds(format!(
        "a {:.1} cm move in {} setpoints: within {:.1} cm {reached} after the ramp, final error {:.1} mm",
        moved * 100.0,
        f.setpoints,
        options.tolerance_m * 100.0,
        f.final_error_m * 1e3
    ))
}

fn judge_hold(o: &Observation, options: &CheckOptions) -> Verdict {
    if !o.setpoint_subscribed {
        return Verdict::Skipped("the driver does not follow robot/setpoint".into());
    }
    let (Some(f), Some((start, end))) = (&o.follow, o.hold_window) else {
        return Verdict::Fails("no move was made, so nothing to hold".into());
    };
    let states: Vec<&Seen> = o
        .seen
        .iter()
        .filter(|s| s.stream == Stream::State && s.phase == Phase::Hold)
        .collect();
    let window_s = end.saturating_sub(start) as f64 * 1e-9;
    let rate = states.len() as f64 / window_s.max(1e-9);
    let min_rate = match o.clock {
        GraphClock::Realtime => options.min_state_hz,
        GraphClock::Lockstep => options.min_heartbeat_hz,
    };
    if rate < min_rate {
        return Verdict::Fails(format!(
            "robot/state {rate:.1} Hz in the {window_s:.1} s after setpoints stopped (at least \
             {min_rate} Hz: the driver must keep reporting)"
        ));
    }
    let drift = states
        .iter()
        .map(|s| distance(s.position, f.target))
        .fold(0.0, f64::max);
    if drift > options.tolerance_m {
        return Verdict::Fails(format!(
            "the gripper drifted {:.2} cm from the last setpoint after setpoints stopped \
             (tolerance {:.2} cm)",
            drift * 100.0,
            options.tolerance_m * 100.0
        ));
    }
    match o.clock {
        GraphClock::Lockstep => {
            let times: std::collections::BTreeSet<u64> =
                states.iter().map(|s| s.driver_time_ns).collect();
            if times.len() > 1 {
                return Verdict::Fails(format!(
                    "driver time went on without setpoints ({} distinct times): a lockstep \
                     driver freezes until the next setpoint",
                    times.len()
                ));
            }
            Verdict::Holds(format!(
                "frozen: {} heartbeat states ({rate:.1} Hz), all of the same driver time, \
                 {:.1} mm from the last setpoint",
                states.len(),
                drift * 1e3
            ))
        }
        GraphClock::Realtime => {
            let Some(report) = o
                .setpoint_stop_reports
                .iter()
                .find(|&&t| t >= start && t <= end)
            else {
                return Verdict::Fails(format!(
                    "held, but {:?} reported no missed robot/setpoint deadline on health in \
                     the {window_s:.1} s after setpoints stopped",
                    options.driver_node
                ));
            };
            Verdict::Holds(format!(
                "held within {:.1} mm at {rate:.0} Hz; the stop reported on health {:.0} ms \
                 after the last setpoint",
                drift * 1e3,
                (report - start) as f64 * 1e-6
            ))
        }
    }
}

/// The verdict on every rule from what the check saw.
pub fn judge(o: &Observation, options: &CheckOptions) -> Report {
    let results = Rule::ALL
        .iter()
        .map(|&rule| RuleResult {
            rule,
            verdict: match rule {
                Rule::Services => judge_services(o, options),
                Rule::SchemaVersion => judge_schema(o),
                Rule::Payload => judge_payload(o),
                Rule::Rates => judge_rates(o, options),
                Rule::Stamps => judge_stamps(o, options),
                Rule::FollowsSetpoints => judge_follow(o, options),
                Rule::HoldsWhenSetpointsStop => judge_hold(o, options),
            },
        })
        .collect();
    Report { results }
}

/// The check's ports on the driver's namespace.
struct Peer {
    depth: Subscriber<DepthTopic>,
    labels: Subscriber<LabelTopic>,
    state: Subscriber<RobotStateTopic>,
    health: Subscriber<HealthTopic>,
    setpoints: parta_runtime::Publisher<RobotSetpointTopic>,
    driver_node: String,
}

fn ipc(e: impl std::fmt::Display) -> IntrospectError {
    IntrospectError::Ipc(e.to_string())
}

impl Peer {
    /// Takes everything queued; returns the newest state it took.
    fn drain(
        &self,
        o: &mut Observation,
        phase: Phase,
    ) -> Result<Option<RobotState>, IntrospectError> {
        fn take<T: Topic>(
            subscriber: &Subscriber<T>,
            stream: Stream,
            phase: Phase,
            o: &mut Observation,
            mut fields: impl FnMut(&T::Header, &[T::Item]) -> (u64, [f64; 3]),
        ) -> Result<(), IntrospectError> {
            loop {
                match subscriber.receive() {
                    Ok(Some(sample)) => {
                        let m = sample.header().message();
                        let (driver_time_ns, position) = fields(sample.header(), sample.payload());
                        o.seen.push(Seen {
                            stream,
                            phase,
                            sequence: m.sequence,
                            origin_ns: m.origin_stamp_ns,
                            publish_ns: m.publish_stamp_ns,
                            receive_ns: now_ns(),
                            driver_time_ns,
                            position,
                        });
                    }
                    Ok(None) => return Ok(()),
                    Err(ReceiveError::Invalid(e)) => o.invalid.push((T::NAME, e)),
                    Err(e) => return Err(ipc(e)),
                }
            }
        }
        take(&self.labels, Stream::Labels, phase, o, |_, _| (0, [0.0; 3]))?;
        take(&self.depth, Stream::Depth, phase, o, |h, _| {
            (h.sim_time_ns, [0.0; 3])
        })?;
        let mut newest = None;
        take(&self.state, Stream::State, phase, o, |_, items| {
            newest = Some(items[0]);
            (items[0].driver_time_ns, items[0].pose.position)
        })?;
        loop {
            match self.health.receive() {
                Ok(Some(sample)) => {
                    let report = sample.payload()[0];
                    if name_from_wire(&report.node).ok() != Some(self.driver_node.as_str()) {
                        continue;
                    }
                    o.driver_health_reports += 1;
                    if report.kind == HealthKind::DeadlineMiss as u8
                        && name_from_wire(&report.subject).ok() == Some(RobotSetpointTopic::NAME)
                    {
                        o.setpoint_stop_reports.push(now_ns());
                    }
                }
                Ok(None) => break,
                Err(ReceiveError::Invalid(e)) => o.invalid.push((HealthTopic::NAME, e)),
                Err(e) => return Err(ipc(e)),
            }
        }
        Ok(newest)
    }

    fn send(&mut self, setpoint: RobotSetpoint) -> Result<(), IntrospectError> {
        self.setpoints
            .publish_copy(PlainHeader::default(), &[setpoint], now_ns())
            .map(|_| ())
            .map_err(ipc)
    }
}

/// Smoothstep from 0 to 1 over `[0, duration]`, and its rate (1/s).
fn ramp(t: f64, duration: f64) -> (f64, f64) {
    if t >= duration {
        return (1.0, 0.0);
    }
    let x = (t / duration).max(0.0);
    (x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x) / duration)
}

/// The setpoint of the move at `t` s after its start.
fn move_setpoint(
    from: &RobotState,
    options: &CheckOptions,
    duration: f64,
    t: f64,
) -> RobotSetpoint {
    let (s, ds) = ramp(t, duration);
    let d = options.displacement_m;
    let mut pose = from.pose;
    pose.position = std::array::from_fn(|i| from.pose.position[i] + d[i] * s);
    RobotSetpoint {
        pose,
        linear_velocity: [d[0] * ds, d[1] * ds, d[2] * ds],
        angular_velocity: [0.0; 3],
        finger_positions: from.finger_positions,
    }
}

/// Watches the driver in `namespace` and moves it (see the module docs); `stop` ends the
/// check early (what was seen so far is returned).
pub fn observe(
    namespace: &str,
    options: &CheckOptions,
    stop: &AtomicBool,
) -> Result<Observation, IntrospectError> {
    let rt = Runtime::builder("driver-check")
        .namespace(namespace)
        .clock(options.clock)
        .create()
        .map_err(ipc)?;
    let mut peer = Peer {
        depth: rt
            .subscriber::<DepthTopic>()
            .polling()
            .create()
            .map_err(ipc)?,
        labels: rt
            .subscriber::<LabelTopic>()
            .polling()
            .create()
            .map_err(ipc)?,
        state: rt
            .subscriber::<RobotStateTopic>()
            .polling()
            .create()
            .map_err(ipc)?,
        health: rt
            .subscriber::<HealthTopic>()
            .polling()
            .create()
            .map_err(ipc)?,
        setpoints: rt.publisher::<RobotSetpointTopic>().create().map_err(ipc)?,
        driver_node: options.driver_node.clone(),
    };
    let start_ns = now_ns();
    let mut o = Observation {
        clock: options.clock,
        start_ns,
        observe_window: (start_ns, start_ns),
        missing_publishers: Vec::new(),
        setpoint_subscribed: false,
        driver_health_reports: 0,
        setpoint_stop_reports: Vec::new(),
        seen: Vec::new(),
        invalid: Vec::new(),
        follow: None,
        hold_window: None,
    };
    let waited = Instant::now();
    loop {
        let missing: Vec<&'static str> = [
            (DepthTopic::NAME, peer.depth.live_publishers()),
            (RobotStateTopic::NAME, peer.state.live_publishers()),
        ]
        .into_iter()
        .filter(|(_, n)| *n == 0)
        .map(|(topic, _)| topic)
        .collect();
        if missing.is_empty() {
            break;
        }
        if waited.elapsed() >= options.service_timeout || stop.load(Ordering::Relaxed) {
            o.missing_publishers = missing;
            return Ok(o);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // The driver subscribes to robot/setpoint when it starts, before its first frame.
    o.observe_window.0 = now_ns();
    let observe_until = Instant::now() + options.observe;
    let mut newest = None;
    while Instant::now() < observe_until && !stop.load(Ordering::Relaxed) {
        newest = peer.drain(&mut o, Phase::Observe)?.or(newest);
        std::thread::sleep(Duration::from_millis(1));
    }
    o.observe_window.1 = now_ns();
    o.setpoint_subscribed = peer.setpoints.subscriber_count() > 0;
    let (true, Some(from)) = (o.setpoint_subscribed, newest) else {
        return Ok(o);
    };
    let distance_m = distance(options.displacement_m, [0.0; 3]);
    let duration = (distance_m / options.speed_m_s.max(1e-6)).max(0.3);
    let target = move_setpoint(&from, options, duration, duration)
        .pose
        .position;
    let mut follow = FollowRun {
        start: from.pose.position,
        target,
        setpoints: 0,
        unanswered: None,
        ramp_end_ns: 0,
        reached_ns: None,
        final_error_m: f64::INFINITY,
    };
    let settle_s = options.settle.as_secs_f64();
    let mut last_position = from.pose.position;
    match options.clock {
        GraphClock::Realtime => {
            let began = Instant::now();
            follow.ramp_end_ns = now_ns() + (duration * 1e9) as u64;
            while began.elapsed().as_secs_f64() < duration + settle_s
                && !stop.load(Ordering::Relaxed)
            {
                let t = began.elapsed().as_secs_f64();
                peer.send(move_setpoint(&from, options, duration, t))?;
                follow.setpoints += 1;
                if let Some(state) = peer.drain(&mut o, Phase::Follow)? {
                    last_position = state.pose.position;
                    if t >= duration
                        && follow.reached_ns.is_none()
                        && distance(last_position, target) <= options.tolerance_m
                    {
                        follow.reached_ns = Some(now_ns());
                    }
                }
                std::thread::sleep(options.setpoint_period);
            }
        }
        GraphClock::Lockstep => {
            let t0 = from.driver_time_ns;
            let mut driver_time = t0;
            follow.ramp_end_ns = t0 + (duration * 1e9) as u64;
            let end_ns = follow.ramp_end_ns + options.settle.as_nanos() as u64;
            // A driver whose time does not advance must not keep the check going forever.
            let most = 1_000_000;
            while driver_time < end_ns && follow.setpoints < most && !stop.load(Ordering::Relaxed) {
                let t = (driver_time - t0) as f64 * 1e-9;
                peer.send(move_setpoint(&from, options, duration, t))?;
                follow.setpoints += 1;
                let asked = Instant::now();
                let answer = loop {
                    if let Some(state) = peer.drain(&mut o, Phase::Follow)?
                        && state.driver_time_ns > driver_time
                    {
                        break Some(state);
                    }
                    if asked.elapsed() >= options.answer_timeout || stop.load(Ordering::Relaxed) {
                        break None;
                    }
                    std::thread::yield_now();
                };
                let Some(state) = answer else {
                    follow.unanswered = Some(follow.setpoints - 1);
                    break;
                };
                driver_time = state.driver_time_ns;
                last_position = state.pose.position;
                if driver_time >= follow.ramp_end_ns
                    && follow.reached_ns.is_none()
                    && distance(last_position, target) <= options.tolerance_m
                {
                    follow.reached_ns = Some(driver_time);
                }
            }
        }
    }
    follow.final_error_m = distance(last_position, target);
    o.follow = Some(follow);
    let hold_start = now_ns();
    let hold_until = Instant::now() + options.hold;
    while Instant::now() < hold_until && !stop.load(Ordering::Relaxed) {
        peer.drain(&mut o, Phase::Hold)?;
        std::thread::sleep(Duration::from_millis(1));
    }
    o.hold_window = Some((hold_start, now_ns()));
    Ok(o)
}

/// [`observe`], then [`judge`].
pub fn check(
    namespace: &str,
    options: &CheckOptions,
    stop: &AtomicBool,
) -> Result<Report, IntrospectError> {
    Ok(judge(&observe(namespace, options, stop)?, options))
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: u64 = 10_000_000_000;
    const MS: u64 = 1_000_000;

    fn seen(
        stream: Stream,
        phase: Phase,
        sequence: u64,
        origin_ns: u64,
        position: [f64; 3],
    ) -> Seen {
        Seen {
            stream,
            phase,
            sequence,
            origin_ns,
            publish_ns: origin_ns + 5 * MS,
            receive_ns: origin_ns + 6 * MS,
            driver_time_ns: origin_ns - BASE,
            position,
        }
    }

    /// What a driver that keeps every rule shows the check: 10 Hz frames with labels,
    /// 250 Hz states (realtime) or 10 Hz heartbeats (lockstep), a 3 cm move, a hold.
    fn good(clock: GraphClock) -> Observation {
        let start = [0.0, 0.0, 1.0];
        let target = [0.0, 0.0, 1.03];
        let mut o = Observation {
            clock,
            start_ns: BASE,
            observe_window: (BASE, BASE + 2000 * MS),
            missing_publishers: Vec::new(),
            setpoint_subscribed: true,
            driver_health_reports: 3,
            setpoint_stop_reports: vec![BASE + 5200 * MS],
            seen: Vec::new(),
            invalid: Vec::new(),
            follow: Some(FollowRun {
                start,
                target,
                setpoints: 1000,
                unanswered: None,
                ramp_end_ns: BASE + 3000 * MS,
                reached_ns: Some(BASE + 3100 * MS),
                final_error_m: 0.001,
            }),
            hold_window: Some((BASE + 5000 * MS, BASE + 6000 * MS)),
        };
        let state_period = match clock {
            GraphClock::Realtime => 4 * MS,
            GraphClock::Lockstep => 100 * MS,
        };
        let (mut frames, mut states) = (0, 0);
        let mut t = BASE;
        while t < BASE + 6000 * MS {
            let phase = if t < BASE + 2000 * MS {
                Phase::Observe
            } else if t < BASE + 5000 * MS {
                Phase::Follow
            } else {
                Phase::Hold
            };
            if (t - BASE).is_multiple_of(100 * MS) {
                o.seen
                    .push(seen(Stream::Labels, phase, frames, t, [0.0; 3]));
                o.seen.push(seen(Stream::Depth, phase, frames, t, [0.0; 3]));
                frames += 1;
            }
            if (t - BASE).is_multiple_of(state_period) {
                let position = if phase == Phase::Observe {
                    start
                } else {
                    target
                };
                let mut s = seen(Stream::State, phase, states, t, position);
                if clock == GraphClock::Lockstep && phase == Phase::Hold {
                    s.driver_time_ns = 5000 * MS;
                }
                o.seen.push(s);
                states += 1;
            }
            t += MS;
        }
        o
    }

    fn fails(o: &Observation, rule: Rule) -> String {
        let report = judge(o, &CheckOptions::default());
        assert!(!report.passed());
        match report.verdict(rule) {
            Verdict::Fails(reason) => reason.clone(),
            other => panic!("{} should fail: {other:?}\n{report}", rule.name()),
        }
    }

    fn only_fails(o: &Observation, rule: Rule) -> String {
        let report = judge(o, &CheckOptions::default());
        for r in &report.results {
            assert_eq!(
                matches!(r.verdict, Verdict::Fails(_)),
                r.rule == rule,
                "{}: {:?}",
                r.rule.name(),
                r.verdict
            );
        }
        fails(o, rule)
    }

    #[test]
    fn a_driver_that_keeps_the_contract_passes_every_rule_on_either_clock() {
        for clock in [GraphClock::Realtime, GraphClock::Lockstep] {
            let report = judge(&good(clock), &CheckOptions::default());
            assert!(report.passed(), "{clock:?}\n{report}");
            assert!(
                report
                    .results
                    .iter()
                    .all(|r| matches!(r.verdict, Verdict::Holds(_))),
                "{report}"
            );
            assert_eq!(report.results.len(), Rule::ALL.len());
            assert!(report.to_string().contains("keeps the contract"));
        }
    }

    #[test]
    fn services_fail_without_a_publisher_or_without_health() {
        let mut o = good(GraphClock::Realtime);
        o.missing_publishers = vec![RobotStateTopic::NAME];
        assert!(fails(&o, Rule::Services).contains("robot/state"));
        let mut o = good(GraphClock::Realtime);
        o.driver_health_reports = 0;
        assert!(only_fails(&o, Rule::Services).contains("\"sim\""));
    }

    #[test]
    fn a_wrong_schema_version_fails_that_rule_only() {
        let mut o = good(GraphClock::Realtime);
        o.invalid.push((
            RobotStateTopic::NAME,
            ValidationError::SchemaVersion {
                topic: RobotStateTopic::NAME,
                found: 99,
                expected: parta_schemas::SCHEMA_VERSION,
            },
        ));
        let reason = only_fails(&o, Rule::SchemaVersion);
        assert!(
            reason.contains("99") && reason.contains("1 messages"),
            "{reason}"
        );
    }

    #[test]
    fn an_invalid_payload_fails_that_rule_only() {
        let mut o = good(GraphClock::Realtime);
        for _ in 0..2 {
            o.invalid.push((
                DepthTopic::NAME,
                ValidationError::NonFinite {
                    topic: DepthTopic::NAME,
                    field: "intrinsics.fx",
                    index: 0,
                },
            ));
        }
        let reason = only_fails(&o, Rule::Payload);
        assert!(
            reason.contains("intrinsics.fx") && reason.contains("2 messages"),
            "{reason}"
        );
    }

    #[test]
    fn slow_frames_or_states_fail_the_rates() {
        let mut o = good(GraphClock::Realtime);
        // 1 frame in 2 s: 0.5 Hz.
        o.seen.retain(|s| {
            !(s.phase == Phase::Observe
                && matches!(s.stream, Stream::Depth | Stream::Labels)
                && s.sequence != 0)
        });
        let reason = only_fails(&o, Rule::Rates);
        assert!(reason.contains("camera/depth 0.5 Hz"), "{reason}");
        let mut o = good(GraphClock::Realtime);
        o.seen.retain(|s| {
            !(s.stream == Stream::State && s.phase == Phase::Observe && s.sequence % 20 != 0)
        });
        let reason = only_fails(&o, Rule::Rates);
        assert!(reason.contains("robot/state 12.5 Hz"), "{reason}");
        // Lockstep idle needs only the heartbeat.
        let report = judge(&good(GraphClock::Lockstep), &CheckOptions::default());
        assert!(matches!(report.verdict(Rule::Rates), Verdict::Holds(d) if d.contains("10.0 Hz")));
        let mut o = good(GraphClock::Realtime);
        o.observe_window = (BASE, BASE);
        assert!(fails(&o, Rule::Rates).contains("window"));
    }

    #[test]
    fn stamps_fail_out_of_order_stale_going_back_or_labels_without_a_frame() {
        let state = |o: &mut Observation, n: usize| -> usize {
            o.seen
                .iter()
                .enumerate()
                .filter(|(_, s)| s.stream == Stream::State)
                .nth(n)
                .unwrap()
                .0
        };
        // An origin on another clock (after the publish stamp).
        let mut o = good(GraphClock::Realtime);
        let i = state(&mut o, 10);
        o.seen[i].origin_ns = o.seen[i].publish_ns + 1;
        assert!(only_fails(&o, Rule::Stamps).contains("out of order"));
        // Received before published.
        let mut o = good(GraphClock::Realtime);
        let i = state(&mut o, 10);
        o.seen[i].receive_ns = o.seen[i].publish_ns - 1;
        assert!(only_fails(&o, Rule::Stamps).contains("out of order"));
        // Too old when it arrives.
        let mut o = good(GraphClock::Realtime);
        let i = state(&mut o, 10);
        o.seen[i].origin_ns -= 2000 * MS;
        let reason = only_fails(&o, Rule::Stamps);
        assert!(reason.contains("old"), "{reason}");
        // Origin stamps going back.
        let mut o = good(GraphClock::Realtime);
        let i = state(&mut o, 10);
        o.seen[i].origin_ns -= 100 * MS;
        let reason = only_fails(&o, Rule::Stamps);
        assert!(reason.contains("before the previous"), "{reason}");
        // Driver time going back.
        let mut o = good(GraphClock::Realtime);
        let i = state(&mut o, 10);
        o.seen[i].driver_time_ns = 0;
        let reason = only_fails(&o, Rule::Stamps);
        assert!(reason.contains("went back"), "{reason}");
        // A label frame whose depth frame never came (not the newest one).
        let mut o = good(GraphClock::Realtime);
        let i = o
            .seen
            .iter()
            .position(|s| s.stream == Stream::Depth && s.sequence == 5)
            .unwrap();
        o.seen.remove(i);
        let reason = only_fails(&o, Rule::Stamps);
        assert!(reason.contains("camera/labels #5"), "{reason}");
        // The newest label frame may go ahead of its depth frame.
        let mut o = good(GraphClock::Realtime);
        let last = o
            .seen
            .iter()
            .rposition(|s| s.stream == Stream::Depth)
            .unwrap();
        o.seen.remove(last);
        assert!(judge(&o, &CheckOptions::default()).passed());
    }

    #[test]
    fn a_driver_that_does_not_follow_or_answer_fails_and_a_sensor_only_one_is_skipped() {
        let mut o = good(GraphClock::Realtime);
        if let Some(f) = &mut o.follow {
            f.final_error_m = 0.029;
        }
        let reason = only_fails(&o, Rule::FollowsSetpoints);
        assert!(
            reason.contains("2.90 cm") && reason.contains("3.0 cm move"),
            "{reason}"
        );
        let mut o = good(GraphClock::Lockstep);
        if let Some(f) = &mut o.follow {
            f.unanswered = Some(11);
        }
        let reason = only_fails(&o, Rule::FollowsSetpoints);
        assert!(reason.contains("setpoint 12 of 1000"), "{reason}");
        let mut o = good(GraphClock::Realtime);
        o.follow = None;
        o.hold_window = None;
        assert!(fails(&o, Rule::FollowsSetpoints).contains("no robot/state"));
        assert!(fails(&o, Rule::HoldsWhenSetpointsStop).contains("no move"));
        let mut o = good(GraphClock::Realtime);
        o.setpoint_subscribed = false;
        o.follow = None;
        o.hold_window = None;
        let report = judge(&o, &CheckOptions::default());
        assert!(report.passed(), "{report}");
        assert!(matches!(
            report.verdict(Rule::FollowsSetpoints),
            Verdict::Skipped(_)
        ));
        assert!(matches!(
            report.verdict(Rule::HoldsWhenSetpointsStop),
            Verdict::Skipped(_)
        ));
    }

    #[test]
    fn a_driver_that_drifts_goes_quiet_or_does_not_report_the_stop_fails_the_hold() {
        let mut o = good(GraphClock::Realtime);
        for s in o
            .seen
            .iter_mut()
            .filter(|s| s.phase == Phase::Hold && s.stream == Stream::State)
        {
            s.position[0] += 0.02;
        }
        let reason = only_fails(&o, Rule::HoldsWhenSetpointsStop);
        assert!(reason.contains("drifted 2.00 cm"), "{reason}");
        let mut o = good(GraphClock::Realtime);
        o.seen.retain(|s| {
            !(s.phase == Phase::Hold && s.stream == Stream::State && s.sequence % 10 != 0)
        });
        let reason = only_fails(&o, Rule::HoldsWhenSetpointsStop);
        assert!(reason.contains("25.0 Hz"), "{reason}");
        let mut o = good(GraphClock::Realtime);
        // A report before the stop does not count.
        o.setpoint_stop_reports = vec![BASE + 4000 * MS];
        let reason = only_fails(&o, Rule::HoldsWhenSetpointsStop);
        assert!(
            reason.contains("reported no missed robot/setpoint"),
            "{reason}"
        );
        // Lockstep: no report is needed, but time must stand still.
        let mut o = good(GraphClock::Lockstep);
        o.setpoint_stop_reports.clear();
        assert!(judge(&o, &CheckOptions::default()).passed());
        for s in o
            .seen
            .iter_mut()
            .filter(|s| s.phase == Phase::Hold && s.stream == Stream::State)
        {
            s.driver_time_ns = s.origin_ns - BASE;
        }
        let reason = only_fails(&o, Rule::HoldsWhenSetpointsStop);
        assert!(reason.contains("freezes"), "{reason}");
    }

    #[test]
    fn the_move_is_a_smooth_ramp_from_the_measured_pose_to_the_displacement() {
        let from = RobotState {
            finger_positions: [0.01, 0.02],
            ..Default::default()
        };
        let options = CheckOptions::default();
        let at = |t| move_setpoint(&from, &options, 1.0, t);
        assert_eq!(at(0.0).pose.position, [0.0, 0.0, 0.0]);
        assert_eq!(at(0.0).linear_velocity, [0.0; 3]);
        assert!((at(0.5).pose.position[2] - 0.015).abs() < 1e-12);
        assert!(
            (at(0.5).linear_velocity[2] - 0.045).abs() < 1e-12,
            "1.5 × mean speed at the middle"
        );
        assert_eq!(
            at(0.5).linear_velocity[..2],
            [0.0, 0.0],
            "no velocity across the move"
        );
        assert_eq!(at(2.0).pose.position, [0.0, 0.0, 0.03]);
        assert_eq!(at(2.0).linear_velocity, [0.0; 3]);
        assert_eq!(at(0.3).finger_positions, [0.01, 0.02]);
        assert_eq!(at(0.3).pose.orientation, from.pose.orientation);
    }

    #[test]
    fn distance_is_euclidean_over_all_three_axes() {
        assert_eq!(distance([1.0, 2.0, 3.0], [3.0, 5.0, 9.0]), 7.0);
        assert_eq!(distance([-1.0, -2.0, -3.0], [1.0, 1.0, 3.0]), 7.0);
    }

    #[test]
    fn the_services_verdict_names_the_topics_and_whether_setpoints_are_followed() {
        let holds =
            |o: &Observation| match judge(o, &CheckOptions::default()).verdict(Rule::Services) {
                Verdict::Holds(d) => d.clone(),
                other => panic!("{other:?}"),
            };
        let text = holds(&good(GraphClock::Realtime));
        assert!(
            text.contains("camera/labels")
                && text.contains("3 health reports")
                && text.contains("followed"),
            "{text}"
        );
        let mut o = good(GraphClock::Realtime);
        o.seen.retain(|s| s.stream != Stream::Labels);
        o.setpoint_subscribed = false;
        let text = holds(&o);
        assert!(
            !text.contains("camera/labels") && text.contains("not subscribed"),
            "{text}"
        );
    }

    #[test]
    fn limits_are_inclusive_exactly_at_the_minimum_rate_age_and_tolerance() {
        let options = CheckOptions::default();
        // Exactly 2 Hz of frames and 50 Hz of states over the 2 s window.
        let mut o = good(GraphClock::Realtime);
        o.seen.retain(|s| {
            s.phase != Phase::Observe
                || match s.stream {
                    Stream::Depth | Stream::Labels => s.sequence % 5 == 0,
                    Stream::State => s.sequence % 5 == 0,
                }
        });
        let report = judge(&o, &options);
        assert!(
            matches!(report.verdict(Rule::Rates), Verdict::Holds(d) if d.contains("camera/depth 2.0 Hz") && d.contains("robot/state 50.0 Hz")),
            "{report}"
        );
        // Stamps equal to each other, and an age of exactly the limit.
        let mut o = good(GraphClock::Realtime);
        let states: Vec<usize> = (0..o.seen.len())
            .filter(|&i| o.seen[i].stream == Stream::State)
            .collect();
        let (a, b) = (states[10], states[11]);
        o.seen[b].origin_ns = o.seen[a].origin_ns;
        o.seen[b].driver_time_ns = o.seen[a].driver_time_ns;
        o.seen[b].publish_ns = o.seen[b].origin_ns;
        o.seen[b].receive_ns = o.seen[b].publish_ns;
        let c = states[12];
        o.seen[c].receive_ns = o.seen[c].origin_ns + options.max_age.as_nanos() as u64;
        o.seen[c].publish_ns = o.seen[c].receive_ns;
        let report = judge(&o, &options);
        assert!(
            matches!(report.verdict(Rule::Stamps), Verdict::Holds(_)),
            "{report}"
        );
        // A final error of exactly the tolerance.
        let mut o = good(GraphClock::Realtime);
        if let Some(f) = &mut o.follow {
            f.final_error_m = options.tolerance_m;
        }
        assert!(matches!(
            judge(&o, &options).verdict(Rule::FollowsSetpoints),
            Verdict::Holds(_)
        ));
    }

    #[test]
    fn the_stamps_verdict_gives_the_oldest_frame_on_arrival() {
        let mut o = good(GraphClock::Realtime);
        // One frame 40 ms old on arrival, one state older still (states do not count).
        let frame = o
            .seen
            .iter()
            .position(|s| s.stream == Stream::Depth && s.sequence == 3)
            .unwrap();
        o.seen[frame].receive_ns = o.seen[frame].origin_ns + 40 * MS;
        o.seen[frame].publish_ns = o.seen[frame].receive_ns;
        let state = o
            .seen
            .iter()
            .position(|s| s.stream == Stream::State && s.sequence == 3)
            .unwrap();
        o.seen[state].receive_ns = o.seen[state].origin_ns + 90 * MS;
        match judge(&o, &CheckOptions::default()).verdict(Rule::Stamps) {
            Verdict::Holds(d) => assert!(d.contains("at most 40.0 ms old"), "{d}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_hold_rate_is_over_the_hold_window_and_its_limits_are_inclusive() {
        // Half a second of holding, states every 4 ms: 250 Hz.
        let mut o = good(GraphClock::Realtime);
        o.hold_window = Some((BASE + 5000 * MS, BASE + 5500 * MS));
        o.seen
            .retain(|s| !(s.phase == Phase::Hold && s.origin_ns >= BASE + 5500 * MS));
        let options = CheckOptions {
            min_state_hz: 200.0,
            ..CheckOptions::default()
        };
        match judge(&o, &options).verdict(Rule::HoldsWhenSetpointsStop) {
            Verdict::Holds(d) => assert!(d.contains("at 250 Hz"), "{d}"),
            other => panic!("{other:?}"),
        }
        // Exactly the minimum rate, and a drift of exactly the tolerance, still hold.
        let at_limit = CheckOptions {
            min_state_hz: 250.0,
            // A power of two: the drift below is exactly it, no rounding either way.
            tolerance_m: 1.0 / 128.0,
            ..CheckOptions::default()
        };
        for s in o
            .seen
            .iter_mut()
            .filter(|s| s.phase == Phase::Hold && s.stream == Stream::State)
        {
            s.position[0] += at_limit.tolerance_m;
        }
        assert!(
            matches!(
                judge(&o, &at_limit).verdict(Rule::HoldsWhenSetpointsStop),
                Verdict::Holds(_)
            ),
            "{}",
            judge(&o, &at_limit)
        );
    }

    #[test]
    fn the_ramp_is_a_smoothstep_over_its_duration() {
        assert_eq!(ramp(0.0, 2.0), (0.0, 0.0));
        let (s, ds) = ramp(1.0, 2.0);
        assert!(
            (s - 0.5).abs() < 1e-12 && (ds - 0.75).abs() < 1e-12,
            "{s} {ds}"
        );
        let (s, ds) = ramp(0.5, 2.0);
        assert!(
            (s - 0.15625).abs() < 1e-12 && (ds - 0.5625).abs() < 1e-12,
            "{s} {ds}"
        );
        assert_eq!(ramp(2.0, 2.0), (1.0, 0.0));
        assert_eq!(ramp(-1.0, 2.0), (0.0, 0.0));
    }
}
