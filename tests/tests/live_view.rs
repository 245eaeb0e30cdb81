//! The live view, watched the way Foxglove watches it: `parta launch launch/sim.toml --view`
//! serves the running main graph over the Foxglove WebSocket protocol, and a plain WebSocket
//! client speaking the protocol (`foxglove.sdk.v1` handshake, `serverInfo`, `advertise`, `subscribe`,
//! binary message data) receives and decodes the affordance cloud, the transforms of the camera
//! and the gripper; `parta view` attaches to the same running graph on a port of its own, serves
//! only the topics asked for, and ends with the graph.

use std::collections::HashMap;
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use foxglove::Decode;
use foxglove::messages::{FrameTransforms, PointCloud};
use parta_e2e::{Launch, binary, unique_namespace};
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// The subprotocol the Foxglove SDK 0.30 negotiates (the app offers it; `foxglove.sdk.v1.1` too).
const SUBPROTOCOL: &str = "foxglove.sdk.v1";
/// The binary opcode of a message on a subscribed channel.
const MESSAGE_DATA: u8 = 0x01;

/// A channel as the server advertised it.
#[derive(Debug, Clone)]
struct Advertised {
    id: u64,
    encoding: String,
    schema_name: String,
}

struct Client {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    server_name: Option<String>,
    channels: HashMap<String, Advertised>,
}

/// One message received on a subscription.
struct Received {
    subscription: u32,
    log_time_ns: u64,
    payload: Vec<u8>,
}

impl Client {
    fn connect(port: u16) -> Self {
        let mut request = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .expect("request");
        request.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            SUBPROTOCOL.parse().expect("header value"),
        );
        let (ws, response) = tungstenite::connect(request).expect("the live view accepts us");
        assert_eq!(
            response
                .headers()
                .get("Sec-WebSocket-Protocol")
                .and_then(|v| v.to_str().ok()),
            Some(SUBPROTOCOL),
            "the server speaks the Foxglove protocol"
        );
        if let MaybeTlsStream::Plain(stream) = ws.get_ref() {
            stream
                .set_read_timeout(Some(Duration::from_secs(2)))
                .expect("read timeout");
        }
        Client {
            ws,
            server_name: None,
            channels: HashMap::new(),
        }
    }

    /// Reads until `on_message` returns true (→ true) or `timeout` passes (→ false); text
    /// frames update what the server told us, binary message data goes to `on_message`.
    fn pump(&mut self, timeout: Duration, mut on_message: impl FnMut(Received) -> bool) -> bool {
        let started = Instant::now();
        while started.elapsed() < timeout {
            let message = match self.ws.read() {
                Ok(m) => m,
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    continue;
                }
                Err(e) => panic!("live view connection: {e}"),
            };
            match message {
                Message::Text(text) => self.told(&text),
                Message::Binary(bytes) => {
                    assert!(bytes.len() >= 13, "a message frame has a 13-byte header");
                    assert_eq!(bytes[0], MESSAGE_DATA, "only message data is binary here");
                    let received = Received {
                        subscription: u32::from_le_bytes(bytes[1..5].try_into().unwrap()),
                        log_time_ns: u64::from_le_bytes(bytes[5..13].try_into().unwrap()),
                        payload: bytes[13..].to_vec(),
                    };
                    if on_message(received) {
                        return true;
                    }
                }
                _ => {}
            }
        }
        false
    }

    fn told(&mut self, text: &str) {
        let value: serde_json::Value = serde_json::from_str(text).expect("server text is JSON");
        match value["op"].as_str() {
            Some("serverInfo") => {
                self.server_name = value["name"].as_str().map(str::to_string);
            }
            Some("advertise") => {
                for channel in value["channels"].as_array().expect("channels") {
                    self.channels.insert(
                        channel["topic"].as_str().expect("topic").to_string(),
                        Advertised {
                            id: channel["id"].as_u64().expect("channel id"),
                            encoding: channel["encoding"].as_str().unwrap_or("").to_string(),
                            schema_name: channel["schemaName"].as_str().unwrap_or("").to_string(),
                        },
                    );
                }
            }
            _ => {}
        }
    }

    /// Waits for `topics` to be advertised.
    fn wait_advertised(&mut self, topics: &[&str]) {
        let deadline = Instant::now() + Duration::from_secs(20);
        while !topics.iter().all(|t| self.channels.contains_key(*t)) {
            assert!(
                Instant::now() < deadline,
                "never advertised: {topics:?}; advertised: {:?}",
                self.channels.keys().collect::<Vec<_>>()
            );
            self.pump(Duration::from_millis(200), |_| false);
        }
    }

    /// Subscribes to `topic` as subscription `id`.
    fn subscribe(&mut self, topic: &str, id: u32) {
        let channel = &self.channels[topic];
        let request = serde_json::json!({
            "op": "subscribe",
            "subscriptions": [{"id": id, "channelId": channel.id}],
        });
        self.ws
            .send(Message::text(request.to_string()))
            .expect("subscribe");
    }
}

fn now_unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .expect("clock after 1970")
        .as_nanos() as u64
}

/// A decoded cloud: its field names and points, each the fields' values.
fn points(cloud: &PointCloud) -> (Vec<String>, Vec<Vec<f32>>) {
    let names: Vec<String> = cloud.fields.iter().map(|f| f.name.clone()).collect();
    let stride = cloud.point_stride as usize;
    assert_eq!(stride, 4 * names.len(), "f32 fields, packed");
    assert_eq!(cloud.data.len() % stride, 0, "whole points only");
    let points = cloud
        .data
        .chunks_exact(stride)
        .map(|p| {
            cloud
                .fields
                .iter()
                .map(|f| {
                    let at = f.offset as usize;
                    f32::from_le_bytes(p[at..at + 4].try_into().unwrap())
                })
                .collect()
        })
        .collect();
    (names, points)
}

fn assert_plausible_cloud(cloud: &PointCloud, fields: &[&str], log_time_ns: u64) {
    let (names, points) = points(cloud);
    assert_eq!(names, fields);
    assert!(points.len() >= 100, "{} points", points.len());
    for p in &points {
        assert!(p.iter().all(|v| v.is_finite()), "{p:?}");
        // The graph's workspace: a cabinet a metre or two in front of the camera.
        assert!(p[..3].iter().all(|v| v.abs() < 5.0), "{p:?}");
    }
    assert_eq!(cloud.frame_id, "world");
    let age_s = (now_unix_ns() as f64 - log_time_ns as f64) / 1e9;
    assert!(
        (-1.0..60.0).contains(&age_s),
        "log time on the Unix timeline, recent: {age_s} s old"
    );
}

/// A `parta view` process, its port, and its stderr lines as they come.
fn parta_view(namespace: &str, topics: &str) -> (Child, u16, std::sync::mpsc::Receiver<String>) {
    let mut child = Command::new(binary("parta"))
        .args([
            "view",
            "--namespace",
            namespace,
            "--listen",
            "127.0.0.1:0",
            "--topics",
            topics,
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("parta view");
    let stderr = child.stderr.take().expect("piped");
    let (tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let port = lines
        .iter()
        .find_map(|l| port_of(&l))
        .expect("parta view ended without listening");
    (child, port, lines)
}

fn port_of(line: &str) -> Option<u16> {
    let rest = line.split("live view of ").nth(1)?;
    let address = rest.split("ws://").nth(1)?.split_whitespace().next()?;
    address.rsplit_once(':')?.1.parse().ok()
}

#[test]
fn a_websocket_client_watches_the_launched_graph_live() {
    let namespace = unique_namespace("live-view");
    let summary = parta_e2e::scratch_file("e2e-live-view", "summary.json");
    let file = parta_e2e::write_launch_doc(
        "e2e-live-view",
        &parta_e2e::keep_acting(parta_e2e::sim_launch(&summary), 20),
        "sim.toml",
    );
    let mut graph = Launch::start_with(&file, &namespace, &["--view", "127.0.0.1:0"]);
    let line = graph
        .wait_for(Duration::from_secs(60), |l| port_of(l).is_some())
        .unwrap_or_else(|| panic!("no live view line:\n{}", graph.transcript()));
    let port = port_of(&line).expect("port");
    assert_ne!(port, 0, "the bound port is reported, not the asked-for 0");

    let mut client = Client::connect(port);
    client.wait_advertised(&["/perception/affordance", "/tf"]);
    assert_eq!(
        client.server_name.as_deref(),
        Some(format!("parta {namespace}").as_str())
    );
    let affordance = client.channels["/perception/affordance"].clone();
    assert_eq!(affordance.encoding, "protobuf");
    assert_eq!(affordance.schema_name, "foxglove.PointCloud");
    assert_eq!(
        client.channels["/tf"].schema_name,
        "foxglove.FrameTransforms"
    );
    client.subscribe("/perception/affordance", 1);
    client.subscribe("/tf", 2);

    let mut frames = std::collections::BTreeSet::new();
    let mut clouds = 0;
    let got_all = client.pump(Duration::from_secs(120), |m| {
        match m.subscription {
            1 => {
                let cloud = PointCloud::decode(m.payload.as_slice()).expect("a PointCloud");
                assert_plausible_cloud(
                    &cloud,
                    &["x", "y", "z", "affordance", "affordance_pre", "primitive"],
                    m.log_time_ns,
                );
                let (_, points) = points(&cloud);
                assert!(
                    points.iter().all(|p| (0.0..=1.0).contains(&p[3])),
                    "affordance is a probability"
                );
                assert!(
                    points.iter().any(|p| p[3] > 0.0),
                    "a heat map, not all zeros"
                );
                clouds += 1;
            }
            2 => {
                let tf = FrameTransforms::decode(m.payload.as_slice()).expect("FrameTransforms");
                for t in tf.transforms {
                    assert_eq!(t.parent_frame_id, "world");
                    frames.insert(t.child_frame_id);
                }
            }
            other => panic!("a message on subscription {other}, never asked for"),
        }
        clouds >= 2 && frames.contains("camera") && frames.contains("gripper")
    });
    assert!(
        got_all,
        "{clouds} affordance clouds, frames {frames:?} within 120 s:\n{}",
        graph.transcript()
    );

    // A second viewer attaches to the same running graph, serving only the cloud.
    let (mut view, view_port, view_lines) = parta_view(&namespace, "perception/cloud,robot/state");
    let mut second = Client::connect(view_port);
    second.wait_advertised(&["/perception/cloud", "/perception/affordance"]);
    second.subscribe("/perception/cloud", 7);
    second.subscribe("/perception/affordance", 8);
    let got_cloud = second.pump(Duration::from_secs(60), |m| {
        assert_eq!(
            m.subscription, 7,
            "perception/affordance is not among the served topics"
        );
        let cloud = PointCloud::decode(m.payload.as_slice()).expect("a PointCloud");
        assert_plausible_cloud(
            &cloud,
            &["x", "y", "z", "normal_x", "normal_y", "normal_z"],
            m.log_time_ns,
        );
        true
    });
    assert!(got_cloud, "no cloud from parta view within 60 s");

    graph.signal(libc::SIGINT);
    let code = graph.finish(Duration::from_secs(60));
    assert!(
        graph
            .seen
            .iter()
            .any(|l| l.contains("live view:") && l.contains("at most 1 clients")),
        "the launcher reports what it served:\n{}",
        graph.transcript()
    );
    assert!(
        code.is_some(),
        "the launcher exited:\n{}",
        graph.transcript()
    );
    // `parta view` ends on its own once the graph is gone.
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(status) = view.try_wait().expect("wait") {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "parta view outlived the graph:\n{}",
            view_lines.try_iter().collect::<Vec<_>>().join("\n")
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let said: Vec<String> = view_lines.try_iter().collect();
    assert!(
        status.success(),
        "parta view: {status}\n{}",
        said.join("\n")
    );
    assert!(
        said.iter().any(|l| l.contains("at most 1 clients")),
        "parta view reports its client:\n{}",
        said.join("\n")
    );
}
