//! # parta-driver-template: a hardware driver to copy
//!
//! A robot integrator's starting point: [`TemplateDriver`] implements [`parta_driver::Driver`]
//! over a device that speaks a byte protocol on a socket ([`protocol`]), the way an arm
//! controller or a depth camera's SDK does. [`fake_device`] is that device, with the timing a
//! real one has, so the template runs (and `parta driver-check` passes) on a laptop.
//!
//! To drive your robot: copy this crate, replace [`protocol`] with your device's protocol or
//! SDK calls, delete [`fake_device`], and keep what the driver does with them:
//!
//! - **Clocks.** A device stamps with its own clock. [`ClockMap`] maps device time to the
//!   host's `CLOCK_MONOTONIC` (the graph's clock for origin stamps) by the smallest
//!   receive-minus-device difference seen, so a stamp is the host time of the event plus the
//!   link's smallest latency, never a later receive time; and it keeps each stream's stamps in
//!   order when the estimate improves.
//! - **Frames.** The camera's own format (`u16` millimetres, 0 = no return) becomes the
//!   graph's (`f32` metres, NaN = no return) straight into shared memory in
//!   [`Driver::capture`]; its intrinsics come from the device, its pose in the world from
//!   your extrinsic calibration ([`TemplateSettings::camera_position`]).
//! - **States.** One `robot/state` per state the arm reports, stamped with its measurement
//!   time; none in between (no stale repeats).
//! - **Setpoints.** The newest setpoint becomes a position command; when setpoints stop the
//!   driver sends a hold ([`Driver::hold`]) and `health` reports it (parta-driver does that).
//! - **Failure.** A closed connection or bytes that are not the protocol end the node with
//!   an error naming the device and what was wrong; the launcher's restart policy brings it
//!   back, and it reconnects.
//!
//! No lockstep: real hardware cannot wait for the graph.

#![warn(missing_docs)]

pub mod fake_device;
pub mod protocol;

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

use parta_driver::{
    Advance, DeviceError, Driver, DriverError, DriverSpec, Frame, RunOptions, StateSample, now_ns,
};
use parta_runtime::{Runtime, Stopped};
use parta_schemas::{DepthFrameHeader, Intrinsics, Pose, RobotSetpoint, RobotState};
use serde::{Deserialize, Serialize};

use crate::fake_device::{FakeDevice, FakeDeviceConfig};
use crate::protocol::{Command, DeviceState, Hello, Message};

/// Settings of the `parta-driver-template` process (`[node.settings]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TemplateSettings {
    /// The device, `host:port`; empty: start the fake device in this process (still behind
    /// a real socket).
    pub device: String,
    /// Extrinsic calibration: the camera's position in the world, m.
    pub camera_position: [f64; 3],
    /// Its orientation, `[x, y, z, w]` (camera axes: x right, y down, z forward).
    pub camera_orientation: [f64; 4],
    /// How often the driver polls the device and publishes, ms.
    pub cycle_ms: f64,
    /// After this long without a setpoint the arm is told to hold, ms.
    pub setpoint_timeout_ms: u64,
    /// How long to wait for the device to answer when connecting, ms.
    pub connect_timeout_ms: u64,
}

impl Default for TemplateSettings {
    fn default() -> Self {
        let device = FakeDeviceConfig::default();
        Self {
            device: String::new(),
            camera_position: device.camera_position,
            camera_orientation: device.camera_orientation,
            cycle_ms: 2.0,
            setpoint_timeout_ms: 200,
            connect_timeout_ms: 5000,
        }
    }
}

impl parta_runtime::NodeSettings for TemplateSettings {
    fn check(&self) -> Result<(), String> {
        if !(self.cycle_ms.is_finite() && self.cycle_ms > 0.0 && self.cycle_ms <= 1000.0) {
            return Err(format!("cycle_ms: {} must be in (0, 1000]", self.cycle_ms));
        }
        if self.setpoint_timeout_ms == 0 {
            return Err("setpoint_timeout_ms: must be at least 1".into());
        }
        let q = self.camera_orientation;
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !self.camera_position.iter().all(|v| v.is_finite()) {
            return Err("camera_position: must be finite".into());
        }
        if !norm.is_finite() || (norm - 1.0).abs() >= 1e-6 {
            return Err(format!(
                "camera_orientation: {q:?} is not a unit quaternion (norm {norm})"
            ));
        }
        if !self.device.is_empty() && self.device.to_socket_addrs().is_err() {
            return Err(format!("device: {:?} is not host:port", self.device));
        }
        Ok(())
    }
}

/// Why the template driver failed.
#[derive(Debug, thiserror::Error)]
pub enum TemplateError {
    /// The device could not be reached or did not introduce itself.
    #[error("device {address}: {reason}")]
    Connect {
        /// Where.
        address: String,
        /// What went wrong.
        reason: String,
    },
    /// The driver loop failed.
    #[error(transparent)]
    Driver(#[from] DriverError),
}

/// Device time to host `CLOCK_MONOTONIC`, from the smallest receive-minus-device difference
/// seen (the offset plus the link's smallest latency).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClockMap {
    offset_ns: Option<i128>,
}

impl ClockMap {
    /// Learns from a message stamped `device_ns` that arrived at host time `received_ns`.
    pub fn observe(&mut self, device_ns: u64, received_ns: u64) {
        let offset = i128::from(received_ns) - i128::from(device_ns);
        self.offset_ns = Some(self.offset_ns.map_or(offset, |o| o.min(offset)));
    }

    /// The host time of device time `device_ns`, never before `not_before` (the stream's
    /// previous stamp: a better estimate must not reorder a stream); `None` before any
    /// message.
    pub fn to_host(&self, device_ns: u64, not_before: u64) -> Option<u64> {
        let host = (i128::from(device_ns) + self.offset_ns?).clamp(0, i128::from(u64::MAX)) as u64;
        Some(host.max(not_before))
    }
}

/// The template driver: a connection to the device and what it last sent.
pub struct TemplateDriver {
    address: String,
    link: TcpStream,
    hello: Hello,
    world_from_camera: Pose,
    cycle: Duration,
    setpoint_timeout: Duration,
    clock: ClockMap,
    inbox: Vec<u8>,
    outbox: Vec<u8>,
    /// The newest state not yet published.
    fresh_state: Option<DeviceState>,
    last_state: DeviceState,
    last_state_origin_ns: u64,
    /// The newest frame's depths, mm, and its exposure (device clock).
    frame_mm: Vec<u16>,
    frame_exposure_device_ns: u64,
    frame_ready: bool,
    last_frame_origin_ns: u64,
    /// The fake device, when this process runs it.
    _device: Option<FakeDevice>,
}

impl TemplateDriver {
    /// Connects to the device in `settings` (or starts the fake one) and waits for its hello.
    pub fn connect(settings: &TemplateSettings) -> Result<Self, TemplateError> {
        let (device, address) = if settings.device.is_empty() {
            let device = FakeDevice::start(FakeDeviceConfig {
                camera_position: settings.camera_position,
                camera_orientation: settings.camera_orientation,
                ..FakeDeviceConfig::default()
            })
            .map_err(|e| TemplateError::Connect {
                address: "(fake)".into(),
                reason: format!("cannot start the fake device: {e}"),
            })?;
            let address = device.address();
            (Some(device), address.to_string())
        } else {
            (None, settings.device.clone())
        };
        let fail = |reason: String| TemplateError::Connect {
            address: address.clone(),
            reason,
        };
        let timeout = Duration::from_millis(settings.connect_timeout_ms.max(1));
        let target: SocketAddr = address
            .to_socket_addrs()
            .map_err(|e| fail(format!("not host:port: {e}")))?
            .next()
            .ok_or_else(|| fail("resolves to no address".into()))?;
        let mut link =
            TcpStream::connect_timeout(&target, timeout).map_err(|e| fail(e.to_string()))?;
        link.set_nodelay(true).map_err(|e| fail(e.to_string()))?;
        link.set_read_timeout(Some(timeout))
            .map_err(|e| fail(e.to_string()))?;
        let mut inbox = Vec::new();
        let waited = Instant::now();
        let (hello, used) = loop {
            match protocol::decode(&inbox) {
                Ok(Some((Message::Hello(hello), used))) => break (hello, used),
                Ok(Some((other, _))) => {
                    return Err(fail(format!("sent {other:?} before its hello")));
                }
                Ok(None) => {}
                Err(e) => return Err(fail(e.to_string())),
            }
            if waited.elapsed() > timeout {
                return Err(fail(format!("no hello within {} ms", timeout.as_millis())));
            }
            let mut chunk = [0u8; 256];
            match link.read(&mut chunk) {
                Ok(0) => return Err(fail("closed the connection before its hello".into())),
                Ok(n) => inbox.extend_from_slice(&chunk[..n]),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e) => return Err(fail(e.to_string())),
            }
        };
        inbox.drain(..used);
        if hello.width == 0 || hello.height == 0 || !(hello.fx > 0.0 && hello.fy > 0.0) {
            return Err(fail(format!("announced an unusable camera: {hello:?}")));
        }
        link.set_nonblocking(true)
            .map_err(|e| fail(e.to_string()))?;
        tracing::info!(
            device = %address,
            width = hello.width,
            height = hello.height,
            fx = hello.fx,
            "device connected"
        );
        Ok(Self {
            address,
            link,
            hello,
            world_from_camera: Pose {
                position: settings.camera_position,
                orientation: settings.camera_orientation,
            },
            cycle: Duration::from_secs_f64(settings.cycle_ms / 1000.0),
            setpoint_timeout: Duration::from_millis(settings.setpoint_timeout_ms),
            clock: ClockMap::default(),
            inbox,
            outbox: Vec::with_capacity(256),
            fresh_state: None,
            last_state: DeviceState::default(),
            last_state_origin_ns: 0,
            frame_mm: Vec::with_capacity(usize::from(hello.width) * usize::from(hello.height)),
            frame_exposure_device_ns: 0,
            frame_ready: false,
            last_frame_origin_ns: 0,
            _device: device,
        })
    }

    /// The camera the device announced.
    pub fn hello(&self) -> Hello {
        self.hello
    }

    fn device_error(&self, what: impl std::fmt::Display) -> DeviceError {
        format!("device {}: {what}", self.address).into()
    }

    /// Reads what the device sent and keeps the newest state and frame.
    fn poll(&mut self) -> Result<(), DeviceError> {
        let mut chunk = [0u8; 16 * 1024];
        loop {
            match self.link.read(&mut chunk) {
                Ok(0) => return Err(self.device_error("closed the connection")),
                Ok(n) => self.inbox.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) => return Err(self.device_error(e)),
            }
        }
        let received = now_ns();
        let mut used = 0;
        loop {
            let message = match protocol::decode(&self.inbox[used..]) {
                Ok(Some((message, n))) => {
                    used += n;
                    message
                }
                Ok(None) => break,
                Err(e) => return Err(self.device_error(e)),
            };
            match message {
                Message::State(state) => {
                    self.clock.observe(state.device_time_ns, received);
                    self.fresh_state = Some(state);
                }
                Message::Frame {
                    exposure_device_ns,
                    width,
                    height,
                    depth_mm_le,
                } => {
                    if (width, height) != (self.hello.width, self.hello.height) {
                        return Err(self.device_error(format!(
                            "sent a {width}×{height} frame after announcing {}×{}",
                            self.hello.width, self.hello.height
                        )));
                    }
                    self.clock.observe(exposure_device_ns, received);
                    self.frame_mm.clear();
                    self.frame_mm.extend(
                        depth_mm_le
                            .chunks_exact(2)
                            .map(|c| u16::from_le_bytes([c[0], c[1]])),
                    );
                    self.frame_exposure_device_ns = exposure_device_ns;
                    self.frame_ready = true;
                }
                Message::Hello(_) | Message::Command(_) | Message::Hold => {
                    return Err(self.device_error(format!(
                        "sent {message:?}, which only a host sends (or only once)"
                    )));
                }
            }
        }
        self.inbox.drain(..used);
        Ok(())
    }

    fn send(&mut self) -> Result<(), DeviceError> {
        let result = self.link.write_all(&self.outbox);
        self.outbox.clear();
        result.map_err(|e| self.device_error(format!("not accepting commands: {e}")))
    }
}

impl Driver for TemplateDriver {
    fn spec(&self) -> DriverSpec {
        DriverSpec {
            width: u32::from(self.hello.width),
            height: u32::from(self.hello.height),
            labels: false,
            cycle: self.cycle,
            cycle_subject: "driver cycle",
            lockstep: false,
            heartbeat: Duration::from_secs(1),
            actuated: true,
            setpoint_timeout: self.setpoint_timeout,
        }
    }

    fn apply(&mut self, setpoint: &RobotSetpoint) -> Result<(), DeviceError> {
        // A position-controlled arm: the pose and the fingers; its controller does the rest.
        protocol::encode_command(
            &mut self.outbox,
            &Command {
                position: setpoint.pose.position,
                orientation: setpoint.pose.orientation,
                fingers: setpoint.finger_positions,
            },
        );
        self.send()
    }

    fn hold(&mut self) -> Result<(), DeviceError> {
        protocol::encode_hold(&mut self.outbox);
        self.send()
    }

    fn advance(&mut self, _since_start: Duration) -> Result<Advance, DeviceError> {
        // The device runs on its own clock: the driver only catches up with what it sent.
        self.poll()?;
        Ok(Advance::OnTime)
    }

    fn frame_due(&mut self) -> bool {
        std::mem::take(&mut self.frame_ready)
    }

    fn capture(
        &mut self,
        depth: &mut [f32],
        _labels: Option<&mut [u16]>,
    ) -> Result<Frame, DeviceError> {
        for (d, &mm) in depth.iter_mut().zip(&self.frame_mm) {
            *d = if mm == 0 {
                f32::NAN
            } else {
                f32::from(mm) * 1e-3
            };
        }
        let exposure_ns = self
            .clock
            .to_host(self.frame_exposure_device_ns, self.last_frame_origin_ns)
            .ok_or_else(|| self.device_error("a frame before any clock sample"))?;
        self.last_frame_origin_ns = exposure_ns;
        let h = self.hello;
        Ok(Frame {
            header: DepthFrameHeader {
                width: u32::from(h.width),
                height: u32::from(h.height),
                intrinsics: Intrinsics {
                    fx: h.fx,
                    fy: h.fy,
                    cx: h.cx,
                    cy: h.cy,
                },
                world_from_camera: self.world_from_camera,
                // Hardware: no simulated time (the schema's convention).
                sim_time_ns: 0,
                ..Default::default()
            },
            exposure_ns,
        })
    }

    fn state(&mut self) -> Result<Option<StateSample>, DeviceError> {
        let Some(s) = self.fresh_state.take() else {
            return Ok(None);
        };
        let origin_ns = self
            .clock
            .to_host(s.device_time_ns, self.last_state_origin_ns)
            .ok_or_else(|| self.device_error("a state before any clock sample"))?;
        self.last_state_origin_ns = origin_ns;
        self.last_state = s;
        Ok(Some(StateSample {
            state: RobotState {
                pose: Pose {
                    position: s.position,
                    orientation: s.orientation,
                },
                linear_velocity: s.velocity,
                angular_velocity: [0.0; 3],
                finger_positions: s.fingers,
                grip_force: 0.0,
                in_contact: 0,
                reserved: 0,
                driver_time_ns: s.device_time_ns,
            },
            origin_ns,
        }))
    }

    fn driver_time_ns(&self) -> u64 {
        self.last_state.device_time_ns
    }
}

/// Runs the template driver on `rt` until SIGINT/SIGTERM or a device failure.
pub fn run(rt: &Runtime, settings: &TemplateSettings) -> Result<Stopped, TemplateError> {
    let mut driver = TemplateDriver::connect(settings)?;
    Ok(parta_driver::run(rt, &mut driver, &RunOptions::default())?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use parta_runtime::NodeSettings;

    #[test]
    fn the_clock_map_takes_the_smallest_delay_and_keeps_a_stream_in_order() {
        let mut clock = ClockMap::default();
        assert_eq!(clock.to_host(5, 0), None, "nothing seen yet");
        // Device time 1000 arrives at host 51_000 (latency 50 µs + offset), then a faster
        // message shows the offset is smaller.
        clock.observe(1_000, 51_000);
        assert_eq!(clock.to_host(2_000, 0), Some(52_000));
        clock.observe(3_000, 43_000);
        assert_eq!(
            clock.to_host(4_000, 0),
            Some(44_000),
            "the smaller offset wins"
        );
        clock.observe(5_000, 90_000);
        assert_eq!(
            clock.to_host(6_000, 0),
            Some(46_000),
            "a slow message teaches nothing"
        );
        // A stream's earlier stamp (from the old estimate) is not undercut.
        assert_eq!(clock.to_host(6_000, 52_000), Some(52_000));
    }

    #[test]
    fn settings_errors_name_the_key() {
        let ok = TemplateSettings::default();
        assert_eq!(ok.check(), Ok(()));
        let bad = |f: fn(&mut TemplateSettings), key: &str| {
            let mut s = TemplateSettings::default();
            f(&mut s);
            let e = s.check().unwrap_err();
            assert!(e.starts_with(key), "{e}");
        };
        bad(|s| s.cycle_ms = 0.0, "cycle_ms");
        bad(|s| s.cycle_ms = f64::NAN, "cycle_ms");
        bad(|s| s.setpoint_timeout_ms = 0, "setpoint_timeout_ms");
        bad(
            |s| s.camera_orientation = [0.0, 0.0, 0.0, 2.0],
            "camera_orientation",
        );
        bad(
            |s| s.camera_position = [f64::NAN, 0.0, 0.0],
            "camera_position",
        );
        bad(|s| s.device = "no port here".into(), "device");
    }

    #[test]
    fn the_driver_reads_the_devices_camera_and_arm_and_commands_it() {
        let settings = TemplateSettings::default();
        let mut driver = TemplateDriver::connect(&settings).unwrap();
        let spec = driver.spec();
        assert_eq!((spec.width, spec.height), (320, 240));
        assert!(spec.actuated && !spec.lockstep);
        let waited = Instant::now();
        let mut state = None;
        let mut frame = None;
        while state.is_none() || frame.is_none() {
            assert!(
                waited.elapsed() < Duration::from_secs(10),
                "nothing from the device"
            );
            driver.advance(waited.elapsed()).unwrap();
            if let Some(s) = driver.state().unwrap() {
                assert!(s.origin_ns <= now_ns(), "stamped on the host clock");
                state = Some(s);
            }
            if driver.frame_due() {
                let mut depth = vec![0.0; 320 * 240];
                let f = driver.capture(&mut depth, None).unwrap();
                assert!(f.exposure_ns <= now_ns());
                assert_eq!(
                    f.header.world_from_camera.position,
                    settings.camera_position
                );
                let centre = depth[120 * 320 + 160];
                assert!((centre - 1.2).abs() < 0.01, "the wall at 1.2 m: {centre}");
                frame = Some(f);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        assert!(!driver.frame_due(), "a frame is due once");
        let start = state.unwrap().state.pose.position;
        let mut setpoint = RobotSetpoint::default();
        setpoint.pose.position = [start[0], start[1], start[2] + 0.05];
        driver.apply(&setpoint).unwrap();
        let waited = Instant::now();
        loop {
            driver.advance(waited.elapsed()).unwrap();
            if let Some(s) = driver.state().unwrap()
                && (s.state.pose.position[2] - (start[2] + 0.05)).abs() < 1e-6
            {
                break;
            }
            assert!(
                waited.elapsed() < Duration::from_secs(5),
                "the arm did not get there"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    #[test]
    fn a_device_that_speaks_another_protocol_is_an_error_naming_it() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let address = listener.local_addr().unwrap().to_string();
        let server = std::thread::spawn(move || {
            let (mut stream, _) = listener.accept().unwrap();
            stream.write_all(b"HTTP/1.1 200 OK\r\n\r\n").unwrap();
            std::thread::sleep(Duration::from_millis(200));
        });
        let settings = TemplateSettings {
            device: address.clone(),
            connect_timeout_ms: 2000,
            ..TemplateSettings::default()
        };
        let e = TemplateDriver::connect(&settings).err().expect("refused");
        let text = e.to_string();
        assert!(
            text.contains(&address) && text.contains("bad magic"),
            "{text}"
        );
        server.join().unwrap();
        // Nobody listening: the address and the OS's reason.
        let e = TemplateDriver::connect(&settings).err().expect("refused");
        assert!(e.to_string().contains(&address), "{e}");
    }
}
