//! # parta-driver
//!
//! What every driver does on the graph (`docs/driver-contract.md`), written once: the driver
//! services (`camera/depth`, `camera/labels`, `robot/state` out, `robot/setpoint` in), the
//! graph's clock, `health` and shutdown. A driver (the sim, a replay, a robot) implements
//! [`Driver`]: where the pixels and the state come from and what a setpoint does; [`run`]
//! does the rest.
//!
//! - **realtime** graphs: [`run`] wakes every [`DriverSpec::cycle`], hands the driver the
//!   newest setpoint (if one came), lets it [`advance`](Driver::advance) to the wall clock,
//!   publishes a frame when the driver has one [due](Driver::frame_due), the driver's
//!   [extras](Driver::publish_extras), and its [state](Driver::state).
//! - **lockstep** graphs (drivers that can step on setpoints, [`DriverSpec::lockstep`]): each
//!   setpoint is applied and followed by one [`step`](Driver::step), then the frame if one
//!   came due, the extras and finally `robot/state`, the peer's cue to send the next setpoint.
//!   While no setpoint arrives, `robot/state` repeats every [`DriverSpec::heartbeat`]; the
//!   first idle heartbeat after steps publishes a frame of the current state unless the last
//!   frame already shows it (so a peer that froze the driver finds the frozen state in the
//!   newest frame), and before the first step every heartbeat repeats the first frame (so
//!   peers that start late can begin). Such frames do not consume [`Driver::frame_due`]: the
//!   periodic camera schedule stays the driver's.
//!
//! Frames are captured straight into shared memory: [`Driver::capture`] fills the loaned
//! depth (and label) buffers, so a camera costs one write per pixel, as in the sim.

#![warn(missing_docs)]

use std::time::{Duration, Instant};

/// The `CLOCK_MONOTONIC` time, ns: what exposure and measurement stamps are taken with.
pub use parta_runtime::now_ns;
use parta_runtime::{
    CallbackProgression, DeadlineMonitor, EventLoop, HealthReporter, Publisher, ReceiveError,
    Runtime, RuntimeError, SendError, Stopped,
};
use parta_schemas::topics::{DepthTopic, LabelTopic, RobotSetpointTopic, RobotStateTopic};
use parta_schemas::{
    DepthFrameHeader, GraphClock, LabelFrameHeader, PlainHeader, RobotSetpoint, RobotState, Topic,
};
use tracing::{info, warn};

/// An error from the device behind a driver (its camera, its arm, its file): any error type.
pub type DeviceError = Box<dyn std::error::Error + Send + Sync>;

/// What a driver offers the graph; read once, when [`run`] starts.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverSpec {
    /// Image width, pixels: every frame has it.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Whether the driver has per-pixel part labels (`camera/labels`; a sim or a recording of
    /// one, never hardware).
    pub labels: bool,
    /// Realtime: how often [`run`] wakes to run a control cycle.
    pub cycle: Duration,
    /// Realtime: what a cycle that fell behind is reported as on `health`.
    pub cycle_subject: &'static str,
    /// Whether the driver can step on setpoints ([`Driver::step`]): lockstep graphs need it.
    pub lockstep: bool,
    /// Lockstep: how often `robot/state` repeats while no setpoint arrives.
    pub heartbeat: Duration,
    /// Whether the driver follows `robot/setpoint` (a robot, the sim); a camera-only driver
    /// or a recording does not, and [`run`] then does not subscribe to it.
    pub actuated: bool,
    /// Realtime: after this long without a setpoint (once one came) the stream counts as
    /// stopped: the driver is told to [hold](Driver::hold) and `health` reports a missed
    /// `robot/setpoint` deadline, once per stop. A realtime trajectory sends one every
    /// control cycle, moving or not, so silence means its sender is gone or stalled.
    pub setpoint_timeout: Duration,
}

/// A captured frame's header and exposure time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// The `camera/depth` header: intrinsics, `world_from_camera`, `sim_time_ns`; its
    /// `width` and `height` must be the [`DriverSpec`]'s.
    pub header: DepthFrameHeader,
    /// When the frame was exposed, `CLOCK_MONOTONIC` ns: the origin stamp of everything that
    /// is computed from it down the graph.
    pub exposure_ns: u64,
}

/// A `robot/state` and the time it was measured (`CLOCK_MONOTONIC` ns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSample {
    /// The state.
    pub state: RobotState,
    /// When it was measured: its origin stamp.
    pub origin_ns: u64,
}

/// How an [`advance`](Driver::advance) went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Advance {
    /// The device is where the wall clock says it should be.
    OnTime,
    /// It fell behind by more than it can catch up (reported on `health` as a missed
    /// [`DriverSpec::cycle`]).
    Behind,
}

/// A robot and its camera as a driver sees them. [`run`] calls these from one thread.
pub trait Driver {
    /// What the driver offers the graph.
    fn spec(&self) -> DriverSpec;
    /// Follows a `robot/setpoint` (the newest one; older ones are not handed over in realtime).
    fn apply(&mut self, setpoint: &RobotSetpoint) -> Result<(), DeviceError>;
    /// Realtime: brings the device up to `since_start` of wall time since [`run`] began.
    fn advance(&mut self, since_start: Duration) -> Result<Advance, DeviceError>;
    /// Lockstep: advances the device by one setpoint's worth of driver time.
    fn step(&mut self) -> Result<(), DeviceError> {
        Err("this driver cannot step on setpoints".into())
    }
    /// Whether a periodic camera frame is due now; a `true` consumes it (the next one is due a
    /// camera period later).
    fn frame_due(&mut self) -> bool;
    /// Fills `depth` (and `labels`, when the spec has them) with a frame of the current scene,
    /// each `width × height` long; in lockstep it may be called whenever the driver is idle.
    fn capture(
        &mut self,
        depth: &mut [f32],
        labels: Option<&mut [u16]>,
    ) -> Result<Frame, DeviceError>;
    /// The state to publish this cycle, if there is one.
    fn state(&mut self) -> Result<Option<StateSample>, DeviceError>;
    /// Lockstep: the driver time, ns (a frame already showing it is not repeated when idle).
    fn driver_time_ns(&self) -> u64;
    /// Realtime: the setpoint stream stopped ([`DriverSpec::setpoint_timeout`]): keep the
    /// device where it is. The default does nothing, for devices that hold their last
    /// position setpoint by themselves; a device that follows velocities must stop here.
    fn hold(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    /// Publishes what only this driver has (the sim's `sim/object_state`), after the frame
    /// and before `robot/state`.
    fn publish_extras(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    /// Whether the driver has nothing more to give (a recording's end): [`run`] returns.
    fn finished(&self) -> bool {
        false
    }
}

/// How [`run`] starts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOptions {
    /// Wait for this many subscribers on `camera/depth` before the first cycle (a driver whose
    /// first frame must not be missed, such as a replay), at most `wait_for`.
    pub wait_for_subscribers: usize,
    /// How long to wait for them.
    pub wait_for: Duration,
}

/// Why a driver stopped on an error.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The graph's clock needs what the driver cannot do.
    #[error(
        "the graph's clock is lockstep, and this driver cannot step on setpoints: run it in a \
         `clock = \"realtime\"` graph"
    )]
    NoLockstep,
    /// The spec cannot be served.
    #[error("driver spec: {0}")]
    Spec(String),
    /// A frame does not match the spec.
    #[error(
        "camera/depth: a {got_width}×{got_height} frame, but the driver announced {width}×{height}"
    )]
    FrameSize {
        /// Announced width.
        width: u32,
        /// Announced height.
        height: u32,
        /// The frame's width.
        got_width: u32,
        /// The frame's height.
        got_height: u32,
    },
    /// The driver made a message its topic refuses (a driver bug: it is not published).
    #[error("the driver's message is invalid: {0}")]
    Invalid(#[from] parta_schemas::ValidationError),
    /// The device failed.
    #[error("device: {0}")]
    Device(#[source] DeviceError),
    /// A port could not be made.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// Publishing failed.
    #[error(transparent)]
    Send(#[from] SendError),
    /// Receiving failed (other than an invalid message, which is dropped and counted).
    #[error(transparent)]
    Receive(#[from] ReceiveError),
}

impl DriverError {
    fn device(e: DeviceError) -> Self {
        DriverError::Device(e)
    }
}

/// Realtime: when the setpoint stream last delivered, and whether its stop was handled.
#[derive(Debug, Default)]
struct SetpointStream {
    last: Option<Instant>,
    holding: bool,
}

impl SetpointStream {
    fn arrived(&mut self, at: Instant) {
        self.last = Some(at);
        self.holding = false;
    }

    /// Whether the stream has just now been silent for `timeout` (true once per stop).
    fn stopped(&mut self, now: Instant, timeout: Duration) -> bool {
        let silent = self
            .last
            .is_some_and(|last| now.saturating_duration_since(last) >= timeout);
        if silent && !self.holding {
            self.holding = true;
            return true;
        }
        false
    }
}

/// How often the driver beats on `health`.
const HEALTH_PERIOD: Duration = Duration::from_secs(1);

/// The driver's services.
struct Ports {
    depth: Publisher<DepthTopic>,
    labels: Option<Publisher<LabelTopic>>,
    state: Publisher<RobotStateTopic>,
    width: u32,
    height: u32,
    /// Driver time of the newest published frame (lockstep: an idle frame is not repeated).
    last_frame_time_ns: Option<u64>,
}

impl Ports {
    fn create(rt: &Runtime, spec: &DriverSpec) -> Result<Self, DriverError> {
        let pixels = spec.width as usize * spec.height as usize;
        if pixels == 0 {
            return Err(DriverError::Spec(format!(
                "a {}×{} camera has no pixels",
                spec.width, spec.height
            )));
        }
        if pixels > parta_schemas::topics::MAX_DEPTH_PIXELS {
            return Err(DriverError::Spec(format!(
                "a {}×{} camera has more pixels than camera/depth carries ({})",
                spec.width,
                spec.height,
                parta_schemas::topics::MAX_DEPTH_PIXELS
            )));
        }
        Ok(Self {
            depth: rt.publisher::<DepthTopic>().max_len(pixels).create()?,
            labels: if spec.labels {
                Some(rt.publisher::<LabelTopic>().max_len(pixels).create()?)
            } else {
                None
            },
            state: rt.publisher::<RobotStateTopic>().create()?,
            width: spec.width,
            height: spec.height,
            last_frame_time_ns: None,
        })
    }

    /// Captures a frame into shared memory and publishes it: labels first, so a consumer that
    /// holds a depth frame already has its labels.
    fn publish_frame(&mut self, driver: &mut impl Driver) -> Result<(), DriverError> {
        let pixels = self.width as usize * self.height as usize;
        let mut depth = self.depth.loan(pixels)?;
        let frame = match &mut self.labels {
            Some(label_publisher) => {
                let mut labels = label_publisher.loan(pixels)?;
                let frame = driver
                    .capture(depth.payload_mut(), Some(labels.payload_mut()))
                    .map_err(DriverError::device)?;
                Self::check_size(self.width, self.height, &frame)?;
                *labels.user_header_mut() = LabelFrameHeader {
                    width: self.width,
                    height: self.height,
                    ..Default::default()
                };
                label_publisher.send(labels, frame.exposure_ns)?;
                frame
            }
            None => driver
                .capture(depth.payload_mut(), None)
                .map_err(DriverError::device)?,
        };
        Self::check_size(self.width, self.height, &frame)?;
        let mut header = frame.header;
        header.message.schema_version = parta_schemas::SCHEMA_VERSION;
        DepthTopic::validate(&header, depth.payload())?;
        *depth.user_header_mut() = header;
        self.depth.send(depth, frame.exposure_ns)?;
        self.last_frame_time_ns = Some(driver.driver_time_ns());
        Ok(())
    }

    fn check_size(width: u32, height: u32, frame: &Frame) -> Result<(), DriverError> {
        if (frame.header.width, frame.header.height) != (width, height) {
            return Err(DriverError::FrameSize {
                width,
                height,
                got_width: frame.header.width,
                got_height: frame.header.height,
            });
        }
        Ok(())
    }

    fn publish_state(&mut self, driver: &mut impl Driver) -> Result<(), DriverError> {
        if let Some(sample) = driver.state().map_err(DriverError::device)? {
            let header = PlainHeader {
                message: parta_schemas::MessageHeader {
                    schema_version: parta_schemas::SCHEMA_VERSION,
                    ..Default::default()
                },
            };
            RobotStateTopic::validate(&header, &[sample.state])?;
            self.state
                .publish_copy(PlainHeader::default(), &[sample.state], sample.origin_ns)?;
        }
        Ok(())
    }

    /// A frame (if due), the extras and the state: what every cycle ends with.
    fn publish_cycle(&mut self, driver: &mut impl Driver) -> Result<(), DriverError> {
        if driver.frame_due() {
            self.publish_frame(driver)?;
        }
        driver.publish_extras().map_err(DriverError::device)?;
        self.publish_state(driver)
    }

    /// Lockstep: a subscriber that connected since the last frame (a sensor restarted while
    /// the scene is frozen) gets that frame; labels first.
    fn serve_late_subscribers(&mut self) {
        if let Some(labels) = &mut self.labels {
            labels.serve_late_subscribers();
        }
        self.depth.serve_late_subscribers();
    }

    fn wait_for_subscribers(&self, options: &RunOptions) {
        let waited = Instant::now();
        while self.depth.subscriber_count() < options.wait_for_subscribers
            && waited.elapsed() < options.wait_for
            && !parta_runtime::termination_requested()
        {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Runs `driver` on the graph of `rt` until SIGINT/SIGTERM, until the driver is
/// [finished](Driver::finished) or until it fails; returns how it ended.
pub fn run(
    rt: &Runtime,
    driver: &mut impl Driver,
    options: &RunOptions,
) -> Result<Stopped, DriverError> {
    let spec = driver.spec();
    if spec.cycle.is_zero() {
        return Err(DriverError::Spec("cycle: must be > 0".into()));
    }
    if spec.actuated && rt.clock() == GraphClock::Realtime && spec.setpoint_timeout.is_zero() {
        return Err(DriverError::Spec("setpoint_timeout: must be > 0".into()));
    }
    let clock = rt.clock();
    if clock == GraphClock::Lockstep && !spec.lockstep {
        return Err(DriverError::NoLockstep);
    }
    let mut ports = Ports::create(rt, &spec)?;
    // Realtime takes the newest setpoint at its own cycle: a polling subscriber, so a 1 kHz
    // setpoint stream costs its publisher no wake-up syscalls. Lockstep waits for them.
    let setpoints = match (spec.actuated, clock) {
        (false, _) => None,
        (true, GraphClock::Realtime) => {
            Some(rt.subscriber::<RobotSetpointTopic>().polling().create()?)
        }
        (true, GraphClock::Lockstep) => Some(rt.subscriber::<RobotSetpointTopic>().create()?),
    };
    let mut monitor = DeadlineMonitor::new(Some(HealthReporter::new(rt)?));
    ports.wait_for_subscribers(options);
    info!(
        clock = clock.as_str(),
        width = spec.width,
        height = spec.height,
        labels = spec.labels,
        subscribers = ports.depth.subscriber_count(),
        "driver up"
    );
    let events = EventLoop::new()?;
    let mut failure: Option<DriverError> = None;
    let stopped = match clock {
        GraphClock::Realtime => {
            let tick = events.every(spec.cycle)?;
            let started = Instant::now();
            let mut stream = SetpointStream::default();
            let mut cycle = |monitor: &mut DeadlineMonitor| -> Result<bool, DriverError> {
                monitor.heartbeat_every(HEALTH_PERIOD);
                if let Some(setpoints) = &setpoints {
                    match setpoints.try_newest_valid(monitor)? {
                        Some(sample) => {
                            let setpoint = sample.payload()[0];
                            drop(sample);
                            driver.apply(&setpoint).map_err(DriverError::device)?;
                            stream.arrived(Instant::now());
                        }
                        None => {
                            if stream.stopped(Instant::now(), spec.setpoint_timeout) {
                                warn!(
                                    timeout_ms = spec.setpoint_timeout.as_millis() as u64,
                                    "robot/setpoint stopped: holding"
                                );
                                driver.hold().map_err(DriverError::device)?;
                                monitor.missed(RobotSetpointTopic::NAME, spec.setpoint_timeout);
                            }
                        }
                    }
                }
                if driver
                    .advance(started.elapsed())
                    .map_err(DriverError::device)?
                    == Advance::Behind
                {
                    monitor.missed(spec.cycle_subject, spec.cycle);
                }
                ports.publish_cycle(driver)?;
                Ok(driver.finished())
            };
            match cycle(&mut monitor) {
                Ok(false) => {}
                Ok(true) => return Ok(Stopped::ByHandler),
                Err(e) => return Err(e),
            }
            events.run(None, |woken| {
                if !woken.by(&tick) {
                    return CallbackProgression::Continue;
                }
                match cycle(&mut monitor) {
                    Ok(false) => CallbackProgression::Continue,
                    Ok(true) => CallbackProgression::Stop,
                    Err(e) => {
                        failure = Some(e);
                        CallbackProgression::Stop
                    }
                }
            })
        }
        GraphClock::Lockstep => {
            ports.publish_cycle(driver)?;
            let on_setpoint = setpoints
                .as_ref()
                .map(|setpoints| events.on_message(setpoints))
                .transpose()?;
            let heartbeat = events.every(spec.heartbeat.max(Duration::from_millis(1)))?;
            let mut stepped_since_heartbeat = false;
            let mut stepped_ever = false;
            events.run(None, |woken| {
                let outcome = (|| -> Result<bool, DriverError> {
                    if let (Some(setpoints), Some(on_setpoint)) = (&setpoints, &on_setpoint)
                        && woken.by(on_setpoint)
                    {
                        while let Some(sample) = setpoints.try_next_valid(&mut monitor)? {
                            let setpoint = sample.payload()[0];
                            drop(sample);
                            driver.apply(&setpoint).map_err(DriverError::device)?;
                            driver.step().map_err(DriverError::device)?;
                            ports.publish_cycle(driver)?;
                            stepped_since_heartbeat = true;
                            stepped_ever = true;
                            if driver.finished() {
                                return Ok(true);
                            }
                        }
                    }
                    if woken.by(&heartbeat) {
                        // A driver may finish while no setpoint comes (its device shut down).
                        if driver.finished() {
                            return Ok(true);
                        }
                        monitor.heartbeat_every(HEALTH_PERIOD);
                        ports.serve_late_subscribers();
                        if !stepped_since_heartbeat {
                            let shown = ports.last_frame_time_ns == Some(driver.driver_time_ns());
                            if !stepped_ever || !shown {
                                ports.publish_frame(driver)?;
                            }
                            ports.publish_state(driver)?;
                        }
                        stepped_since_heartbeat = false;
                    }
                    Ok(false)
                })();
                match outcome {
                    Ok(false) => CallbackProgression::Continue,
                    Ok(true) => CallbackProgression::Stop,
                    Err(e) => {
                        failure = Some(e);
                        CallbackProgression::Stop
                    }
                }
            })
        }
    }?;
    if let Some(e) = failure {
        return Err(e);
    }
    if monitor.misses() > 0 {
        warn!(
            misses = monitor.misses(),
            "the driver fell behind the wall clock"
        );
    }
    Ok(stopped)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

    const W: u32 = 4;
    const H: u32 = 3;

    /// A device that counts: its frames show their index in every pixel, its state's
    /// `driver_time_ns` is its step count, and it ends after `frames` frames (realtime) or
    /// `steps` steps (lockstep).
    struct Counting {
        spec: DriverSpec,
        frames: u64,
        steps: u64,
        captured: u64,
        stepped: u64,
        applied: Vec<f64>,
        /// How often the driver was told to hold.
        held: u64,
        frame_every_steps: u64,
        wrong_width: bool,
        zero_focal: bool,
        /// Realtime: finished only once this is set (when there is one).
        release: Option<Arc<AtomicBool>>,
    }

    impl Counting {
        fn new(lockstep: bool) -> Self {
            Self {
                spec: DriverSpec {
                    width: W,
                    height: H,
                    labels: true,
                    cycle: Duration::from_millis(2),
                    cycle_subject: "count",
                    lockstep,
                    heartbeat: Duration::from_millis(20),
                    actuated: true,
                    setpoint_timeout: Duration::from_millis(60),
                },
                frames: 3,
                steps: 4,
                captured: 0,
                stepped: 0,
                applied: Vec::new(),
                held: 0,
                frame_every_steps: 2,
                wrong_width: false,
                zero_focal: false,
                release: None,
            }
        }
    }

    impl Driver for Counting {
        fn spec(&self) -> DriverSpec {
            self.spec.clone()
        }
        fn apply(&mut self, setpoint: &RobotSetpoint) -> Result<(), DeviceError> {
            self.applied.push(setpoint.finger_positions[0]);
            Ok(())
        }
        fn advance(&mut self, _since_start: Duration) -> Result<Advance, DeviceError> {
            Ok(Advance::OnTime)
        }
        fn hold(&mut self) -> Result<(), DeviceError> {
            self.held += 1;
            Ok(())
        }
        fn step(&mut self) -> Result<(), DeviceError> {
            if !self.spec.lockstep {
                return Err("not a lockstep device".into());
            }
            self.stepped += 1;
            Ok(())
        }
        fn frame_due(&mut self) -> bool {
            if self.spec.lockstep {
                self.stepped.is_multiple_of(self.frame_every_steps)
            } else {
                self.captured < self.frames
            }
        }
        fn capture(
            &mut self,
            depth: &mut [f32],
            labels: Option<&mut [u16]>,
        ) -> Result<Frame, DeviceError> {
            let index = self.captured;
            self.captured += 1;
            depth.fill(index as f32);
            if let Some(labels) = labels {
                labels.fill(index as u16 + 100);
            }
            Ok(Frame {
                header: DepthFrameHeader {
                    width: if self.wrong_width { W + 1 } else { W },
                    height: H,
                    intrinsics: parta_schemas::Intrinsics {
                        fx: if self.zero_focal { 0.0 } else { 2.0 },
                        fy: 2.0,
                        cx: 2.0,
                        cy: 1.5,
                    },
                    sim_time_ns: self.stepped,
                    ..Default::default()
                },
                exposure_ns: 1_000 + index,
            })
        }
        fn state(&mut self) -> Result<Option<StateSample>, DeviceError> {
            Ok(Some(StateSample {
                state: RobotState {
                    driver_time_ns: self.stepped,
                    ..Default::default()
                },
                origin_ns: 5_000 + self.stepped,
            }))
        }
        fn driver_time_ns(&self) -> u64 {
            self.stepped
        }
        fn finished(&self) -> bool {
            if self.spec.lockstep {
                self.stepped >= self.steps
            } else {
                self.captured >= self.frames
                    && self
                        .release
                        .as_ref()
                        .is_none_or(|r| r.load(Ordering::Relaxed))
            }
        }
    }

    fn runtime(clock: GraphClock, name: &str) -> Runtime {
        static N: AtomicU64 = AtomicU64::new(0);
        let ns = format!(
            "parta-driver-test-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        Runtime::builder(name)
            .namespace(&ns)
            .clock(clock)
            .create()
            .unwrap()
    }

    fn peer(rt: &Runtime, name: &str) -> Runtime {
        Runtime::builder(name)
            .namespace(rt.namespace())
            .clock(rt.clock())
            .create()
            .unwrap()
    }

    #[test]
    fn a_lockstep_graph_refuses_a_driver_that_cannot_step() {
        let rt = runtime(GraphClock::Lockstep, "driver");
        let err = run(&rt, &mut Counting::new(false), &RunOptions::default()).unwrap_err();
        assert!(matches!(err, DriverError::NoLockstep), "{err}");
        assert!(err.to_string().contains("realtime"), "{err}");
    }

    #[test]
    fn a_spec_without_pixels_or_cycle_is_refused() {
        let rt = runtime(GraphClock::Realtime, "driver");
        let mut no_pixels = Counting::new(false);
        no_pixels.spec.height = 0;
        let err = run(&rt, &mut no_pixels, &RunOptions::default()).unwrap_err();
        assert!(err.to_string().contains("4×0"), "{err}");
        let mut no_cycle = Counting::new(false);
        no_cycle.spec.cycle = Duration::ZERO;
        let err = run(&rt, &mut no_cycle, &RunOptions::default()).unwrap_err();
        assert!(err.to_string().contains("cycle"), "{err}");
        let mut too_large = Counting::new(false);
        too_large.spec.width = 100_000;
        too_large.spec.height = 100_000;
        let err = run(&rt, &mut too_large, &RunOptions::default()).unwrap_err();
        assert!(err.to_string().contains("more pixels"), "{err}");
    }

    #[test]
    fn a_frame_of_another_size_than_announced_is_an_error_naming_both_sizes() {
        let rt = runtime(GraphClock::Realtime, "driver");
        let mut driver = Counting::new(false);
        driver.wrong_width = true;
        let err = run(&rt, &mut driver, &RunOptions::default()).unwrap_err();
        assert!(
            matches!(
                err,
                DriverError::FrameSize {
                    got_width: 5,
                    width: 4,
                    ..
                }
            ),
            "{err}"
        );
        assert!(
            err.to_string().contains("5×3") && err.to_string().contains("4×3"),
            "{err}"
        );
    }

    #[test]
    fn a_frame_its_topic_would_refuse_is_an_error_naming_the_field() {
        let rt = runtime(GraphClock::Realtime, "driver");
        let mut driver = Counting::new(false);
        driver.zero_focal = true;
        let err = run(&rt, &mut driver, &RunOptions::default()).unwrap_err();
        assert!(matches!(err, DriverError::Invalid(_)), "{err}");
        assert!(err.to_string().contains("intrinsics.fx"), "{err}");
    }

    #[test]
    fn realtime_publishes_each_due_frame_labels_first_with_its_stamps_and_ends_when_finished() {
        let rt = runtime(GraphClock::Realtime, "observer");
        let depth = rt.subscriber::<DepthTopic>().create().unwrap();
        let labels = rt.subscriber::<LabelTopic>().create().unwrap();
        let states = rt.subscriber::<RobotStateTopic>().create().unwrap();
        // The driver runs beside the observer (a dropped publisher takes its undelivered
        // samples with it) and may finish once the observer has its frames.
        let release = Arc::new(AtomicBool::new(false));
        let node = {
            let namespace = rt.namespace().to_owned();
            let release = release.clone();
            std::thread::spawn(move || {
                let rt = Runtime::builder("driver")
                    .namespace(&namespace)
                    .create()
                    .unwrap();
                let mut driver = Counting::new(false);
                driver.release = Some(release);
                let options = RunOptions {
                    wait_for_subscribers: 1,
                    wait_for: Duration::from_secs(20),
                };
                let stopped = run(&rt, &mut driver, &options).map_err(|e| e.to_string());
                (stopped, driver.captured)
            })
        };
        let waited = Instant::now();
        let mut frames = Vec::new();
        let mut label_frames = Vec::new();
        let mut state_count = 0;
        while frames.len() < 3 {
            assert!(
                waited.elapsed() < Duration::from_secs(20),
                "frames: {frames:?}"
            );
            // Labels first: whenever a depth frame is there, its labels are too.
            let mut idle = true;
            while let Some(d) = depth.receive().unwrap() {
                let l = labels
                    .receive()
                    .unwrap()
                    .expect("the labels of a depth frame");
                let (dh, lh) = (d.header().message, l.header().message);
                assert_eq!(
                    (dh.sequence, dh.origin_stamp_ns),
                    (lh.sequence, lh.origin_stamp_ns)
                );
                assert!(
                    lh.publish_stamp_ns <= dh.publish_stamp_ns,
                    "labels after depth"
                );
                assert_eq!((l.header().width, l.header().height), (W, H));
                assert_eq!(d.payload().len(), (W * H) as usize);
                let index = dh.sequence;
                assert_eq!(dh.origin_stamp_ns, 1_000 + index, "the exposure stamp");
                assert!(d.payload().iter().all(|&v| v == index as f32));
                assert!(l.payload().iter().all(|&v| v == index as u16 + 100));
                frames.push(index);
                label_frames.push(lh.sequence);
                idle = false;
            }
            while let Some(s) = states.receive().unwrap() {
                assert_eq!(s.header().message.origin_stamp_ns, 5_000);
                state_count += 1;
            }
            if idle {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        assert_eq!(frames, vec![0, 1, 2]);
        assert!(
            labels.receive().unwrap().is_none(),
            "labels without a frame"
        );
        release.store(true, Ordering::Relaxed);
        let (stopped, captured) = node.join().unwrap();
        assert_eq!(stopped.unwrap(), Stopped::ByHandler);
        assert_eq!(captured, 3, "a frame only when one is due");
        assert!(state_count >= 2, "a state each cycle: {state_count}");
    }

    #[test]
    fn lockstep_steps_once_per_setpoint_and_repeats_state_and_the_first_frame_while_idle() {
        let rt = runtime(GraphClock::Lockstep, "driver");
        let namespace = rt.namespace().to_owned();
        let observer = peer(&rt, "observer");
        let depth = observer.subscriber::<DepthTopic>().create().unwrap();
        let states = observer.subscriber::<RobotStateTopic>().create().unwrap();
        let mut setpoints = observer.publisher::<RobotSetpointTopic>().create().unwrap();
        let node = std::thread::spawn(move || {
            let rt = Runtime::builder("driver")
                .namespace(&namespace)
                .clock(GraphClock::Lockstep)
                .create()
                .unwrap();
            let mut driver = Counting::new(true);
            let stopped = run(&rt, &mut driver, &RunOptions::default());
            (stopped.map_err(|e| e.to_string()), driver)
        });
        drop(rt);
        // Waits for `count` states showing driver time `time`; returns the frames' times seen
        // up to then (an idle frame goes out before the heartbeat's state).
        let wait = |time: u64, count: usize| -> Vec<u64> {
            let waited = Instant::now();
            let mut seen = 0;
            while seen < count {
                assert!(
                    waited.elapsed() < Duration::from_secs(20),
                    "no state {time}"
                );
                match states.receive().unwrap() {
                    Some(s) if s.payload()[0].driver_time_ns == time => seen += 1,
                    Some(_) => {}
                    None => std::thread::sleep(Duration::from_millis(1)),
                }
            }
            let mut frames = Vec::new();
            while let Some(d) = depth.receive().unwrap() {
                frames.push(d.header().sim_time_ns);
            }
            frames
        };
        // Idle before the first setpoint: the first frame repeats with the state.
        let first = wait(0, 3);
        assert!(
            first.len() >= 2 && first.iter().all(|&t| t == 0),
            "{first:?}"
        );
        // Frames every second step; idle after a step that has no frame yet: one frame of it.
        for (k, expected, idle_states) in [
            (1, vec![1], 3),
            (2, vec![2], 3),
            (3, vec![3], 3),
            (4, vec![4], 1),
        ] {
            let setpoint = RobotSetpoint {
                finger_positions: [k as f64 * 0.001, 0.0],
                ..Default::default()
            };
            setpoints
                .publish_copy(PlainHeader::default(), &[setpoint], now_ns())
                .unwrap();
            assert_eq!(wait(k, idle_states), expected, "after setpoint {k}");
        }
        let (stopped, driver) = node.join().unwrap();
        assert_eq!(stopped.unwrap(), Stopped::ByHandler);
        assert_eq!(driver.stepped, 4);
        assert_eq!(driver.applied, vec![0.001, 0.002, 0.003, 0.004]);
    }

    /// A driver's thread: how its run ended, and the driver.
    type DriverThread = std::thread::JoinHandle<(Result<Stopped, String>, Counting)>;

    /// Runs a realtime `Counting` driver (never finished until released) in a thread on
    /// `rt`'s namespace; returns it when released.
    fn realtime_driver(rt: &Runtime, actuated: bool) -> (Arc<AtomicBool>, DriverThread) {
        let release = Arc::new(AtomicBool::new(false));
        let namespace = rt.namespace().to_owned();
        let released = release.clone();
        let node = std::thread::spawn(move || {
            let rt = Runtime::builder("driver")
                .namespace(&namespace)
                .create()
                .unwrap();
            let mut driver = Counting::new(false);
            driver.spec.actuated = actuated;
            driver.frames = 1;
            driver.release = Some(released);
            let stopped = run(&rt, &mut driver, &RunOptions::default()).map_err(|e| e.to_string());
            (stopped, driver)
        });
        (release, node)
    }

    fn wait_until(what: &str, mut done: impl FnMut() -> bool) {
        let waited = Instant::now();
        while !done() {
            assert!(waited.elapsed() < Duration::from_secs(20), "{what}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    #[test]
    fn realtime_holds_and_reports_once_per_stop_of_the_setpoint_stream() {
        use parta_schemas::topics::HealthTopic;
        let rt = runtime(GraphClock::Realtime, "observer");
        let health = rt.subscriber::<HealthTopic>().create().unwrap();
        let mut setpoints = rt.publisher::<RobotSetpointTopic>().create().unwrap();
        let (release, node) = realtime_driver(&rt, true);
        wait_until("the driver subscribes to robot/setpoint", || {
            setpoints.subscriber_count() == 1
        });
        let misses = || {
            let mut subjects = Vec::new();
            while let Some(h) = health.receive().unwrap() {
                let report = h.payload()[0];
                if report.kind == parta_schemas::HealthKind::DeadlineMiss as u8 {
                    subjects.push(
                        parta_schemas::name_from_wire(&report.subject)
                            .unwrap()
                            .to_owned(),
                    );
                }
            }
            subjects
        };
        let mut reported = Vec::new();
        // Two bursts of setpoints, each followed by silence beyond the timeout: two stops.
        for burst in 0..2 {
            for k in 0..30 {
                let setpoint = RobotSetpoint {
                    finger_positions: [(burst * 100 + k) as f64 * 1e-4, 0.0],
                    ..Default::default()
                };
                setpoints
                    .publish_copy(PlainHeader::default(), &[setpoint], now_ns())
                    .unwrap();
                std::thread::sleep(Duration::from_millis(2));
            }
            wait_until("the stop is reported", || {
                reported.extend(misses());
                reported.len() > burst
            });
            // Silence goes on: no second report for the same stop.
            std::thread::sleep(Duration::from_millis(200));
            reported.extend(misses());
            assert_eq!(reported.len(), burst + 1, "{reported:?}");
        }
        release.store(true, Ordering::Relaxed);
        let (stopped, driver) = node.join().unwrap();
        assert_eq!(stopped.unwrap(), Stopped::ByHandler);
        assert_eq!(reported, vec!["robot/setpoint"; 2]);
        assert_eq!(driver.held, 2, "told to hold once per stop");
        assert!(driver.applied.len() >= 2, "{:?}", driver.applied);
    }

    #[test]
    fn a_driver_that_is_not_actuated_does_not_subscribe_to_setpoints_nor_holds() {
        let rt = runtime(GraphClock::Realtime, "observer");
        let states = rt.subscriber::<RobotStateTopic>().create().unwrap();
        let setpoints = rt.publisher::<RobotSetpointTopic>().create().unwrap();
        let (release, node) = realtime_driver(&rt, false);
        wait_until("the driver runs", || states.receive().unwrap().is_some());
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(setpoints.subscriber_count(), 0);
        release.store(true, Ordering::Relaxed);
        let (stopped, driver) = node.join().unwrap();
        assert_eq!(stopped.unwrap(), Stopped::ByHandler);
        assert_eq!(driver.held, 0);
    }
}
