//! A fake arm and depth camera behind a TCP socket, with the timing real ones have: the arm
//! reports at its own rate on its own clock and moves toward its last command at a limited
//! speed (holding where a command leaves it); the camera exposes at its frame rate and
//! delivers each frame a readout time later. It stands in for the robot when you develop or
//! test a driver; delete it when you copy the template for real hardware.
//!
//! The scene it sees: a floor, a wall (a cabinet front) in front of the camera, and the palm
//! as a 3 cm sphere, so frames show the arm move.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::protocol::{self, Command, DeviceState, Hello, Message};

/// How the fake device behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct FakeDeviceConfig {
    /// Camera image, px.
    pub width: u16,
    /// Camera image, px.
    pub height: u16,
    /// Frames per second.
    pub camera_hz: f64,
    /// Exposure to delivery.
    pub readout: Duration,
    /// Arm states per second.
    pub state_hz: f64,
    /// The arm's speed limit, m/s.
    pub max_speed_m_s: f64,
    /// Where the palm starts, world frame, m.
    pub start_position: [f64; 3],
    /// The camera's pose in the world (what the driver's extrinsic calibration says).
    pub camera_position: [f64; 3],
    /// Its orientation `[x, y, z, w]` (camera axes: x right, y down, z forward).
    pub camera_orientation: [f64; 4],
    /// The wall's distance along world x, m.
    pub wall_x: f64,
}

/// Looking along world +x from 0.4 m up: camera x = world −y, camera y = world −z.
pub const FORWARD_LOOKING: [f64; 4] = [-0.5, 0.5, -0.5, 0.5];

impl Default for FakeDeviceConfig {
    fn default() -> Self {
        Self {
            width: 320,
            height: 240,
            camera_hz: 15.0,
            readout: Duration::from_millis(20),
            state_hz: 250.0,
            max_speed_m_s: 0.5,
            start_position: [0.3, 0.0, 0.5],
            camera_position: [-0.4, 0.0, 0.4],
            camera_orientation: FORWARD_LOOKING,
            wall_x: 0.8,
        }
    }
}

impl FakeDeviceConfig {
    /// The intrinsics the camera announces (about 60° horizontal field of view).
    pub fn hello(&self) -> Hello {
        let f = 0.875 * f64::from(self.width);
        Hello {
            width: self.width,
            height: self.height,
            fx: f,
            fy: f,
            cx: (f64::from(self.width) - 1.0) / 2.0,
            cy: (f64::from(self.height) - 1.0) / 2.0,
        }
    }
}

/// The device, serving one connection at a time (a driver that restarts reconnects) until
/// dropped.
pub struct FakeDevice {
    address: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl FakeDevice {
    /// Starts the device on an ephemeral port of 127.0.0.1.
    pub fn start(config: FakeDeviceConfig) -> std::io::Result<Self> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        listener.set_nonblocking(true)?;
        let address = listener.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("fake-device".into())
                .spawn(move || serve(listener, config, &stop))?
        };
        Ok(Self {
            address,
            stop,
            thread: Some(thread),
        })
    }

    /// Where it listens.
    pub fn address(&self) -> SocketAddr {
        self.address
    }
}

impl Drop for FakeDevice {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The arm and the camera: state that outlives a connection.
struct Hardware {
    config: FakeDeviceConfig,
    booted: Instant,
    position: [f64; 3],
    velocity: [f64; 3],
    target: Command,
    last_move: Instant,
    /// Frames exposed and not yet delivered: (exposure device time, depths).
    in_readout: std::collections::VecDeque<(u64, Vec<u16>)>,
    next_exposure_ns: u64,
    next_state_ns: u64,
}

impl Hardware {
    fn new(config: FakeDeviceConfig) -> Self {
        let target = Command {
            position: config.start_position,
            orientation: [0.0, 0.0, 0.0, 1.0],
            fingers: [0.04, 0.04],
        };
        Self {
            position: config.start_position,
            velocity: [0.0; 3],
            target,
            booted: Instant::now(),
            last_move: Instant::now(),
            in_readout: Default::default(),
            next_exposure_ns: 0,
            next_state_ns: 0,
            config,
        }
    }

    fn device_ns(&self) -> u64 {
        self.booted.elapsed().as_nanos() as u64
    }

    /// Moves the palm toward the command, at most at the speed limit.
    fn move_arm(&mut self) {
        let dt = self.last_move.elapsed().as_secs_f64();
        self.last_move = Instant::now();
        let delta: [f64; 3] = std::array::from_fn(|i| self.target.position[i] - self.position[i]);
        let distance = delta.iter().map(|d| d * d).sum::<f64>().sqrt();
        let step = (self.config.max_speed_m_s * dt).min(distance);
        let scale = if distance > 0.0 { step / distance } else { 0.0 };
        for (i, d) in delta.iter().enumerate() {
            self.position[i] += d * scale;
            self.velocity[i] = if dt > 0.0 { d * scale / dt } else { 0.0 };
        }
    }

    fn state(&self) -> DeviceState {
        DeviceState {
            device_time_ns: self.device_ns(),
            position: self.position,
            orientation: self.target.orientation,
            velocity: self.velocity,
            fingers: self.target.fingers,
        }
    }

    /// The depth image of the scene as the camera sees it now, mm (0 = no return).
    fn expose(&self) -> Vec<u16> {
        let c = &self.config;
        let hello = c.hello();
        let [qx, qy, qz, qw] = c.camera_orientation;
        let rotate = |v: [f64; 3]| -> [f64; 3] {
            // v' = q v q*, expanded.
            let t = [
                2.0 * (qy * v[2] - qz * v[1]),
                2.0 * (qz * v[0] - qx * v[2]),
                2.0 * (qx * v[1] - qy * v[0]),
            ];
            [
                v[0] + qw * t[0] + (qy * t[2] - qz * t[1]),
                v[1] + qw * t[1] + (qz * t[0] - qx * t[2]),
                v[2] + qw * t[2] + (qx * t[1] - qy * t[0]),
            ]
        };
        let eye = c.camera_position;
        let palm = self.position;
        let mut depth = Vec::with_capacity(usize::from(c.width) * usize::from(c.height));
        for v in 0..c.height {
            for u in 0..c.width {
                // A ray whose camera-frame z is 1: the hit's parameter is its depth.
                let ray = [
                    (f64::from(u) - hello.cx) / hello.fx,
                    (f64::from(v) - hello.cy) / hello.fy,
                    1.0,
                ];
                let d = rotate(ray);
                let mut nearest = f64::INFINITY;
                if d[0] > 1e-9 {
                    let t = (c.wall_x - eye[0]) / d[0];
                    let z = eye[2] + t * d[2];
                    if t > 0.0 && (0.0..=1.2).contains(&z) {
                        nearest = nearest.min(t);
                    }
                }
                if d[2] < -1e-9 {
                    nearest = nearest.min(-eye[2] / d[2]);
                }
                // The palm: |eye + t d − palm| = r.
                let oc: [f64; 3] = std::array::from_fn(|i| eye[i] - palm[i]);
                let a = d.iter().map(|x| x * x).sum::<f64>();
                let b = 2.0 * (0..3).map(|i| oc[i] * d[i]).sum::<f64>();
                let cc = oc.iter().map(|x| x * x).sum::<f64>() - 0.03 * 0.03;
                let disc = b * b - 4.0 * a * cc;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    if t > 0.0 {
                        nearest = nearest.min(t);
                    }
                }
                depth.push(if nearest.is_finite() && nearest < 10.0 {
                    (nearest * 1000.0).round() as u16
                } else {
                    0
                });
            }
        }
        depth
    }
}

fn serve(listener: TcpListener, config: FakeDeviceConfig, stop: &AtomicBool) {
    let mut hardware = Hardware::new(config);
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                if let Err(e) = connection(stream, &mut hardware, stop) {
                    tracing::info!("fake device: connection ended: {e}");
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                hardware.move_arm();
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(e) => {
                tracing::warn!("fake device: accept failed: {e}");
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

fn connection(mut stream: TcpStream, hw: &mut Hardware, stop: &AtomicBool) -> std::io::Result<()> {
    stream.set_nodelay(true)?;
    let mut out = Vec::new();
    protocol::encode_hello(&mut out, &hw.config.hello());
    stream.write_all(&out)?;
    stream.set_nonblocking(true)?;
    let mut inbox = Vec::new();
    let mut chunk = [0u8; 4096];
    let camera_period_ns = (1e9 / hw.config.camera_hz) as u64;
    let state_period_ns = (1e9 / hw.config.state_hz) as u64;
    let readout_ns = hw.config.readout.as_nanos() as u64;
    while !stop.load(Ordering::Relaxed) {
        loop {
            match stream.read(&mut chunk) {
                Ok(0) => return Err(ErrorKind::ConnectionAborted.into()),
                Ok(n) => inbox.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) => return Err(e),
            }
        }
        let mut used = 0;
        loop {
            match protocol::decode(&inbox[used..]) {
                Ok(Some((message, n))) => {
                    used += n;
                    match message {
                        Message::Command(command) => hw.target = command,
                        Message::Hold => hw.target.position = hw.position,
                        _ => {}
                    }
                }
                Ok(None) => break,
                // A device drops a host that speaks nonsense.
                Err(e) => return Err(std::io::Error::new(ErrorKind::InvalidData, e)),
            }
        }
        inbox.drain(..used);
        hw.move_arm();
        out.clear();
        let now = hw.device_ns();
        if now >= hw.next_state_ns {
            hw.next_state_ns = now + state_period_ns;
            protocol::encode_state(&mut out, &hw.state());
        }
        if now >= hw.next_exposure_ns {
            hw.next_exposure_ns = now + camera_period_ns;
            hw.in_readout.push_back((now, hw.expose()));
        }
        while let Some((exposed, _)) = hw.in_readout.front()
            && hw.device_ns() >= exposed + readout_ns
        {
            let (exposed, depth) = hw.in_readout.pop_front().expect("a frame in readout");
            protocol::encode_frame(&mut out, exposed, hw.config.width, hw.config.height, &depth);
        }
        if !out.is_empty() {
            // Blocking for the write: a slow host slows the device's stream, as a full socket
            // buffer does on a real link.
            stream.set_nonblocking(false)?;
            stream.write_all(&out)?;
            stream.set_nonblocking(true)?;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_camera_sees_the_wall_ahead_the_floor_below_and_the_palm() {
        let config = FakeDeviceConfig::default();
        let hw = Hardware::new(config.clone());
        let depth = hw.expose();
        let (w, h) = (usize::from(config.width), usize::from(config.height));
        assert_eq!(depth.len(), w * h);
        // The centre ray runs along world +x at the camera's height: the wall, 1.2 m ahead,
        // unless the palm is in the way (it is at 0.5 m up, the centre at 0.4 m: not quite).
        let centre = depth[(h / 2) * w + w / 2];
        assert!((1195..=1205).contains(&centre), "{centre} mm");
        // The bottom row looks down at the floor, nearer than the wall.
        let bottom = depth[(h - 1) * w + w / 2];
        assert!(bottom > 0 && bottom < centre, "{bottom} mm");
        // The palm, 0.7 m ahead: the nearest thing in view, a little above the centre.
        let nearest = depth.iter().filter(|&&d| d > 0).min().copied().unwrap();
        assert!((660..=700).contains(&nearest), "{nearest} mm");
        let at = depth.iter().position(|&d| d == nearest).unwrap();
        assert!(at / w < h / 2, "the palm is above the optical axis");
    }

    #[test]
    fn the_arm_moves_toward_its_command_no_faster_than_its_limit_and_holds() {
        let started = Instant::now();
        let mut hw = Hardware::new(FakeDeviceConfig::default());
        hw.target.position = [0.3, 0.0, 0.6];
        std::thread::sleep(Duration::from_millis(50));
        hw.move_arm();
        let moved = hw.position[2] - 0.5;
        let limit = 0.5 * started.elapsed().as_secs_f64();
        assert!(
            moved > 0.0 && moved <= limit,
            "{moved} m, at most {limit} m"
        );
        assert!(
            hw.position[0] == 0.3 && hw.position[1] == 0.0,
            "straight up"
        );
        std::thread::sleep(Duration::from_millis(300));
        hw.move_arm();
        assert!((hw.position[2] - 0.6).abs() < 1e-12, "{:?}", hw.position);
        std::thread::sleep(Duration::from_millis(20));
        hw.move_arm();
        assert_eq!(hw.velocity, [0.0; 3], "at rest on the target");
    }
}
