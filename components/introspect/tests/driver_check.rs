//! `driver_check` against drivers that run: one that keeps the contract on either clock, and
//! one per rule that breaks it, each on the parta-driver API (or, where that API cannot be
//! made to break a rule, a raw publisher beside a good driver).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use parta_driver::{
    Advance, DeviceError, Driver, DriverSpec, Frame, RunOptions, StateSample, now_ns, run,
};
use parta_introspect::driver_check::{CheckOptions, Report, Rule, Verdict, check};
use parta_runtime::Runtime;
use parta_schemas::topics::{DepthTopic, RobotStateTopic};
use parta_schemas::{
    DepthFrameHeader, GraphClock, Intrinsics, MessageHeader, PlainHeader, RobotSetpoint,
    RobotState, Topic,
};

const W: u32 = 32;
const H: u32 = 24;

/// How a test driver breaks the contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    None,
    /// A 1 Hz camera.
    SlowCamera,
    /// Exposure stamps from the wall clock (`CLOCK_REALTIME`), not `CLOCK_MONOTONIC`.
    WallClockStamps,
    /// Setpoints are taken and ignored.
    IgnoresSetpoints,
    /// When told to hold, the arm sags (its brake is released).
    SagsWhenSetpointsStop,
}

/// A gantry whose palm follows position setpoints with a 30 ms lag, and a camera looking at
/// a wall 1 m away.
struct Gantry {
    fault: Fault,
    position: [f64; 3],
    target: [f64; 3],
    driver_time_ns: u64,
    frame_period_ns: u64,
    next_frame_ns: u64,
    sagging: bool,
    stop: Arc<AtomicBool>,
}

const LOCKSTEP_STEP_NS: u64 = 4_000_000;

impl Gantry {
    fn new(fault: Fault, stop: Arc<AtomicBool>) -> Self {
        Self {
            fault,
            position: [0.1, 0.0, 0.5],
            target: [0.1, 0.0, 0.5],
            driver_time_ns: 0,
            frame_period_ns: if fault == Fault::SlowCamera {
                1_000_000_000
            } else {
                50_000_000
            },
            next_frame_ns: 0,
            sagging: false,
            stop,
        }
    }

    fn move_for(&mut self, dt_s: f64) {
        if self.sagging {
            self.position[2] -= 0.05 * dt_s;
            return;
        }
        let k = 1.0 - (-dt_s / 0.03).exp();
        for i in 0..3 {
            self.position[i] += (self.target[i] - self.position[i]) * k;
        }
    }
}

impl Driver for Gantry {
    fn spec(&self) -> DriverSpec {
        DriverSpec {
            width: W,
            height: H,
            labels: false,
            cycle: Duration::from_millis(2),
            cycle_subject: "gantry cycle",
            lockstep: true,
            heartbeat: Duration::from_millis(50),
            actuated: true,
            setpoint_timeout: Duration::from_millis(100),
        }
    }
    fn apply(&mut self, setpoint: &RobotSetpoint) -> Result<(), DeviceError> {
        if self.fault != Fault::IgnoresSetpoints {
            self.target = setpoint.pose.position;
        }
        self.sagging = false;
        Ok(())
    }
    fn advance(&mut self, since_start: Duration) -> Result<Advance, DeviceError> {
        let now = since_start.as_nanos() as u64;
        self.move_for(now.saturating_sub(self.driver_time_ns) as f64 * 1e-9);
        self.driver_time_ns = now;
        Ok(Advance::OnTime)
    }
    fn step(&mut self) -> Result<(), DeviceError> {
        self.move_for(LOCKSTEP_STEP_NS as f64 * 1e-9);
        self.driver_time_ns += LOCKSTEP_STEP_NS;
        Ok(())
    }
    fn hold(&mut self) -> Result<(), DeviceError> {
        self.target = self.position;
        self.sagging = self.fault == Fault::SagsWhenSetpointsStop;
        Ok(())
    }
    fn frame_due(&mut self) -> bool {
        if self.driver_time_ns < self.next_frame_ns {
            return false;
        }
        self.next_frame_ns = self.driver_time_ns + self.frame_period_ns;
        true
    }
    fn capture(
        &mut self,
        depth: &mut [f32],
        _labels: Option<&mut [u16]>,
    ) -> Result<Frame, DeviceError> {
        let exposure_ns = match self.fault {
            Fault::WallClockStamps => std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)?
                .as_nanos() as u64,
            _ => now_ns(),
        };
        depth.fill(1.0);
        Ok(Frame {
            header: DepthFrameHeader {
                width: W,
                height: H,
                intrinsics: Intrinsics {
                    fx: 30.0,
                    fy: 30.0,
                    cx: 16.0,
                    cy: 12.0,
                },
                sim_time_ns: self.driver_time_ns,
                ..Default::default()
            },
            exposure_ns,
        })
    }
    fn state(&mut self) -> Result<Option<StateSample>, DeviceError> {
        let mut state = RobotState {
            driver_time_ns: self.driver_time_ns,
            ..Default::default()
        };
        state.pose.position = self.position;
        Ok(Some(StateSample {
            state,
            origin_ns: now_ns(),
        }))
    }
    fn driver_time_ns(&self) -> u64 {
        self.driver_time_ns
    }
    fn finished(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

fn namespace() -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "parta-driver-check-test-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A gantry on its own thread in `namespace`, until `stop`.
fn start_gantry(
    namespace: &str,
    clock: GraphClock,
    fault: Fault,
    stop: &Arc<AtomicBool>,
) -> JoinHandle<()> {
    let namespace = namespace.to_owned();
    let stop = stop.clone();
    std::thread::spawn(move || {
        let rt = Runtime::builder("gantry")
            .namespace(&namespace)
            .clock(clock)
            .create()
            .unwrap();
        let mut gantry = Gantry::new(fault, stop.clone());
        let result = run(&rt, &mut gantry, &RunOptions::default());
        assert!(
            stop.load(Ordering::Relaxed),
            "the gantry stopped by itself: {result:?}"
        );
        result.unwrap();
    })
}

fn options(clock: GraphClock) -> CheckOptions {
    CheckOptions {
        driver_node: "gantry".into(),
        clock,
        service_timeout: Duration::from_secs(2),
        observe: Duration::from_millis(800),
        settle: Duration::from_millis(600),
        hold: Duration::from_millis(600),
        // Two cores run every test of this file at once.
        min_state_hz: 20.0,
        ..CheckOptions::default()
    }
}

/// Checks `namespace`, then stops the gantry.
fn check_and_stop(
    namespace: &str,
    clock: GraphClock,
    stop: &Arc<AtomicBool>,
    gantry: Option<JoinHandle<()>>,
) -> Report {
    let report = check(namespace, &options(clock), &AtomicBool::new(false)).unwrap();
    stop.store(true, Ordering::Relaxed);
    if let Some(gantry) = gantry {
        gantry.join().unwrap();
    }
    report
}

fn fails(report: &Report, rule: Rule) -> String {
    assert!(!report.passed(), "{report}");
    match report.verdict(rule) {
        Verdict::Fails(reason) => reason.clone(),
        other => panic!("{} should fail: {other:?}\n{report}", rule.name()),
    }
}

fn checked(clock: GraphClock, fault: Fault) -> Report {
    let ns = namespace();
    let stop = Arc::new(AtomicBool::new(false));
    let gantry = start_gantry(&ns, clock, fault, &stop);
    check_and_stop(&ns, clock, &stop, Some(gantry))
}

#[test]
fn a_driver_that_keeps_the_contract_passes_in_realtime_and_in_lockstep() {
    for clock in [GraphClock::Realtime, GraphClock::Lockstep] {
        let report = checked(clock, Fault::None);
        assert!(report.passed(), "{clock:?}\n{report}");
        for rule in Rule::ALL {
            assert!(
                matches!(report.verdict(rule), Verdict::Holds(_)),
                "{clock:?} {}: {:?}",
                rule.name(),
                report.verdict(rule)
            );
        }
    }
}

#[test]
fn services_rule_fails_when_the_driver_publishes_no_robot_state() {
    let ns = namespace();
    // A camera alone, beating on health.
    let rt = Runtime::builder("gantry").namespace(&ns).create().unwrap();
    let mut depth = rt
        .publisher::<DepthTopic>()
        .max_len((W * H) as usize)
        .create()
        .unwrap();
    let mut health =
        parta_runtime::DeadlineMonitor::new(Some(parta_runtime::HealthReporter::new(&rt).unwrap()));
    let report = std::thread::scope(|scope| {
        let checker =
            scope.spawn(|| check(&ns, &options(GraphClock::Realtime), &AtomicBool::new(false)));
        while !checker.is_finished() {
            health.heartbeat();
            let mut frame = depth.loan((W * H) as usize).unwrap();
            frame.payload_mut().fill(1.0);
            let (_, header) = good_frame_header();
            *frame.user_header_mut() = header;
            depth.send(frame, now_ns()).unwrap();
            std::thread::sleep(Duration::from_millis(50));
        }
        checker.join().unwrap().unwrap()
    });
    let reason = fails(&report, Rule::Services);
    assert!(
        reason.contains("robot/state") && !reason.contains("camera/depth"),
        "{reason}"
    );
}

fn good_frame_header() -> (u64, DepthFrameHeader) {
    (
        now_ns(),
        DepthFrameHeader {
            width: W,
            height: H,
            intrinsics: Intrinsics {
                fx: 30.0,
                fy: 30.0,
                cx: 16.0,
                cy: 12.0,
            },
            ..Default::default()
        },
    )
}

/// A good gantry, and beside it `rogue` publishing every 20 ms on the same namespace until the
/// check ends.
fn checked_with_rogue(mut rogue: impl FnMut(&Runtime)) -> Report {
    let ns = namespace();
    let stop = Arc::new(AtomicBool::new(false));
    let gantry = start_gantry(&ns, GraphClock::Realtime, Fault::None, &stop);
    let rt = Runtime::builder("rogue").namespace(&ns).create().unwrap();
    let report = std::thread::scope(|scope| {
        let checker =
            scope.spawn(|| check(&ns, &options(GraphClock::Realtime), &AtomicBool::new(false)));
        let started = Instant::now();
        while !checker.is_finished() {
            if started.elapsed() > Duration::from_millis(300) {
                rogue(&rt);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        checker.join().unwrap().unwrap()
    });
    stop.store(true, Ordering::Relaxed);
    gantry.join().unwrap();
    report
}

#[test]
fn schema_version_rule_fails_on_a_state_of_another_schema_version() {
    let mut publisher = None;
    let report = checked_with_rogue(|rt| {
        // Through iceoryx2 itself: parta's publishers always stamp this build's version.
        let publisher = publisher.get_or_insert_with(|| {
            let name = ServiceName::new(&rt.service_name(RobotStateTopic::NAME)).unwrap();
            rt.node()
                .service_builder(&name)
                .publish_subscribe::<[RobotState]>()
                .user_header::<PlainHeader>()
                .open()
                .unwrap()
                .publisher_builder()
                .create()
                .unwrap()
        });
        let mut sample = publisher.loan_slice_uninit(1).unwrap();
        sample.payload_mut()[0].write(RobotState::default());
        // SAFETY: the one item was written just above.
        let mut sample = unsafe { sample.assume_init() };
        let mut message = MessageHeader::new(0, now_ns(), now_ns());
        message.schema_version = parta_schemas::SCHEMA_VERSION + 7;
        *sample.user_header_mut() = PlainHeader { message };
        sample.send().unwrap();
    });
    let reason = fails(&report, Rule::SchemaVersion);
    assert!(
        reason.contains(&format!(
            "schema version {}",
            parta_schemas::SCHEMA_VERSION + 7
        )),
        "{reason}"
    );
    assert!(
        matches!(report.verdict(Rule::Payload), Verdict::Holds(_)),
        "{report}"
    );
}

#[test]
fn payload_rule_fails_on_a_depth_frame_with_non_finite_intrinsics() {
    let mut publisher = None;
    let report = checked_with_rogue(|rt| {
        let publisher = publisher.get_or_insert_with(|| {
            rt.publisher::<DepthTopic>()
                .max_len((W * H) as usize)
                .create()
                .unwrap()
        });
        let mut frame = publisher.loan((W * H) as usize).unwrap();
        frame.payload_mut().fill(1.0);
        let (stamp, mut header) = good_frame_header();
        header.intrinsics.fx = f64::NAN;
        *frame.user_header_mut() = header;
        publisher.send(frame, stamp).unwrap();
    });
    let reason = fails(&report, Rule::Payload);
    assert!(
        reason.contains(DepthTopic::NAME) && reason.contains("intrinsics is not finite"),
        "{reason}"
    );
    assert!(
        matches!(report.verdict(Rule::SchemaVersion), Verdict::Holds(_)),
        "{report}"
    );
}

#[test]
fn rates_rule_fails_on_a_1_hz_camera() {
    let report = checked(GraphClock::Realtime, Fault::SlowCamera);
    let reason = fails(&report, Rule::Rates);
    assert!(
        reason.contains("camera/depth") && !reason.contains("robot/state"),
        "{reason}"
    );
}

#[test]
fn stamps_rule_fails_on_frames_stamped_with_the_wall_clock() {
    let report = checked(GraphClock::Realtime, Fault::WallClockStamps);
    let reason = fails(&report, Rule::Stamps);
    assert!(
        reason.contains("camera/depth") && reason.contains("CLOCK_MONOTONIC"),
        "{reason}"
    );
}

#[test]
fn follows_rule_fails_on_a_driver_that_ignores_setpoints_on_either_clock() {
    for clock in [GraphClock::Realtime, GraphClock::Lockstep] {
        let report = checked(clock, Fault::IgnoresSetpoints);
        let reason = fails(&report, Rule::FollowsSetpoints);
        assert!(
            reason.contains("ended 3.00 cm from the setpoint"),
            "{clock:?}: {reason}"
        );
    }
}

#[test]
fn hold_rule_fails_on_a_driver_that_sags_when_setpoints_stop() {
    let report = checked(GraphClock::Realtime, Fault::SagsWhenSetpointsStop);
    let reason = fails(&report, Rule::HoldsWhenSetpointsStop);
    assert!(reason.contains("drifted"), "{reason}");
    assert!(
        matches!(report.verdict(Rule::FollowsSetpoints), Verdict::Holds(_)),
        "{report}"
    );
}
