//! Helpers of the process tests: the real binary as a child process (namespace and settings
//! through the launcher's environment variables, stderr and exit report captured to files),
//! tiny random weights, synthetic clouds, and waiting on conditions with timeouts.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use parta_runtime::Runtime;
use parta_schemas::{CloudPoint, Topic};

/// A temporary directory unique to this test process and `name`, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("parta-perc-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Self(dir)
    }

    pub fn path(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Saves a tiny random model (and its sidecar) as `dir/model.safetensors`.
pub fn tiny_weights(dir: &TempDir, seed: u64) -> PathBuf {
    tiny_weights_with(dir, seed, parta_model::net::ModelConfig::tiny())
}

/// A perception node's binary `exe` as `node` on `weights`, reporting every 0.2 s, with
/// `extra` settings lines.
pub fn start_perception_node(
    exe: &str,
    dir: &TempDir,
    ns: &str,
    node: &str,
    extra: &str,
    weights: &Path,
) -> NodeProcess {
    let settings = format!(
        "weights = {:?}\nreport_every_s = 0.2\n{extra}",
        path_str(weights)
    );
    NodeProcess::start(exe, dir, ns, node, &settings)
}

/// [`tiny_weights`] whose backbone sees each cloud in its camera's view frame.
pub fn tiny_camera_frame_weights(dir: &TempDir, seed: u64) -> PathBuf {
    let config = parta_model::net::ModelConfig {
        view_frame: parta_model::net::ViewFrame::Camera,
        ..parta_model::net::ModelConfig::tiny()
    };
    tiny_weights_with(dir, seed, config)
}

/// [`tiny_weights`] of another configuration.
fn tiny_weights_with(dir: &TempDir, seed: u64, config: parta_model::net::ModelConfig) -> PathBuf {
    let path = dir.path("model.safetensors");
    parta_model::net::Model::new(config, &candle_core::Device::Cpu, seed)
        .expect("tiny model")
        .save(&path)
        .expect("save tiny model");
    path
}

/// A node binary running as a child process; killed on drop if still running.
pub struct NodeProcess {
    child: Child,
    stderr: PathBuf,
    report: PathBuf,
}

impl NodeProcess {
    pub fn start(exe: &str, dir: &TempDir, ns: &str, node: &str, settings: &str) -> Self {
        let stderr = dir.path(&format!("{node}.stderr"));
        let report = dir.path(&format!("{node}.report.json"));
        let child = Command::new(exe)
            .env(parta_schemas::names::NAMESPACE_ENV, ns)
            .env(parta_schemas::names::NODE_NAME_ENV, node)
            .env(parta_schemas::names::SETTINGS_ENV, settings)
            .env(parta_runtime::telemetry::REPORT_FILE_ENV, &report)
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).expect("stderr file"))
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {exe}: {e}"));
        Self {
            child,
            stderr,
            report,
        }
    }

    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// Panics (with the node's stderr) if the node has exited.
    pub fn assert_running(&mut self) {
        if let Some(status) = self.child.try_wait().expect("try_wait") {
            panic!("node exited with {status}; stderr:\n{}", self.stderr());
        }
    }

    /// Waits up to `timeout` for the node to exit by itself.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return Some(status);
            }
            if Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGTERM; requires a clean exit within 10 s; returns the exit report and stderr.
    pub fn stop<R: serde::de::DeserializeOwned>(mut self) -> (R, String) {
        // SAFETY: plain kill(2) on our own child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let status = self
            .wait_exit(Duration::from_secs(10))
            .unwrap_or_else(|| panic!("no exit on SIGTERM; stderr:\n{}", self.stderr()));
        let stderr = self.stderr();
        assert!(
            status.success(),
            "exit {status} on SIGTERM; stderr:\n{stderr}"
        );
        let text = std::fs::read_to_string(&self.report)
            .unwrap_or_else(|e| panic!("exit report {}: {e}", self.report.display()));
        (serde_json::from_str(&text).expect("report JSON"), stderr)
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Waits until `T`'s service in `rt`'s graph has at least `count` subscribers, failing early
/// if the node died.
pub fn wait_for_subscribers<T: Topic>(rt: &Runtime, count: usize, node: &mut NodeProcess) {
    let name = rt.service_name(T::NAME);
    let service_name = ServiceName::new(&name).expect("service name");
    // Loading weights and the model's first allocation dominate; generous for a loaded machine.
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let service = rt
            .node()
            .service_builder(&service_name)
            .publish_subscribe::<[T::Item]>()
            .user_header::<T::Header>()
            .open();
        if let Ok(service) = service
            && service.dynamic_config().number_of_subscribers() >= count
        {
            return;
        }
        node.assert_running();
        assert!(Instant::now() < deadline, "nobody subscribed to {name}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Polls `f` until it returns `Some`, for at most `timeout`.
pub fn poll_until<T>(what: &str, timeout: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Waits until the node's stderr contains `text` (e.g. the periodic summary).
pub fn wait_for_log(node: &NodeProcess, text: &str) {
    poll_until(text, Duration::from_secs(30), || {
        node.stderr().contains(text).then_some(())
    });
}

/// Number of label bands of [`front_cloud`].
pub const BANDS: u16 = 6;

/// A cabinet front seen from +x: `n` points on a slightly bumpy plane, normals toward +x,
/// labels 1..=[`BANDS`] in vertical bands when `labelled` (0 otherwise).
pub fn front_cloud(n: usize, labelled: bool, seed: u64) -> Vec<CloudPoint> {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 33) as f32) / (1u64 << 31) as f32
    };
    (0..n)
        .map(|_| {
            let (u, v) = (next(), next());
            let y = -0.4 + 0.8 * u;
            let z = 0.2 + 0.8 * v;
            let band = ((u * BANDS as f32) as u16).min(BANDS - 1);
            // Odd bands stick out like handles, so the front is not one plane.
            let x = 0.6 + 0.03 * (band % 2) as f32 + 0.002 * next();
            CloudPoint {
                position: [x, y, z],
                normal: [1.0, 0.0, 0.0],
                label: if labelled { band + 1 } else { 0 },
                reserved: 0,
            }
        })
        .collect()
}

pub fn path_str(p: &Path) -> String {
    p.display().to_string()
}
