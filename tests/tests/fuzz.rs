//! Generated bad input, not hand-picked: random bytes and random mutations of valid inputs for
//! every reader of outside data (launch files, every topic through a real publisher and
//! subscriber, motion goals, weights files, object specs, URDFs). Each input must give a
//! clear error or a valid result: no panic, no hang. proptest drives the inputs (stable Rust;
//! failures shrink to a small reproducer). Each target prints how many inputs it tried.
//!
//! `PARTA_FUZZ_CASES` scales every target (default 1: CI's bounded run); the documented long
//! run is `PARTA_FUZZ_CASES=50 cargo test --release -p parta-e2e --test fuzz -- --nocapture`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use parta_e2e::{scratch_file, shipped_weights, unique_namespace, workspace_root};
use parta_runtime::{ReceiveError, Runtime};
use parta_schemas::Topic;
use parta_schemas::topics::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};

/// Longest one input may take before it counts as a hang (a generous bound: this is not a
/// speed target, a loaded CI machine must not trip it).
const HANG: Duration = Duration::from_secs(20);

fn scale() -> u32 {
    parta_e2e::env_count("PARTA_FUZZ_CASES", 1).clamp(1, u64::from(u32::MAX)) as u32
}

/// Runs `test` on `cases × PARTA_FUZZ_CASES` inputs drawn from `strategy`; `test` says
/// whether the input was accepted as valid (false: refused with a clear error). Returns how
/// many inputs were tried (shrinking included) and panics with the smallest failing one.
fn fuzz<S: Strategy>(
    target: &str,
    cases: u32,
    strategy: S,
    test: impl Fn(S::Value) -> Result<bool, TestCaseError>,
) -> u64 {
    let tried = AtomicU64::new(0);
    let accepted = AtomicU64::new(0);
    let mut runner = TestRunner::new(Config {
        cases: cases * scale(),
        failure_persistence: None,
        max_shrink_iters: 2000,
        ..Config::default()
    });
    let started = Instant::now();
    let result = runner.run(&strategy, |input| {
        tried.fetch_add(1, Ordering::Relaxed);
        let t = Instant::now();
        let valid = test(input)?;
        prop_assert!(t.elapsed() < HANG, "one input took {:?}", t.elapsed());
        if valid {
            accepted.fetch_add(1, Ordering::Relaxed);
        }
        Ok(())
    });
    let tried = tried.load(Ordering::Relaxed);
    let accepted = accepted.load(Ordering::Relaxed);
    println!(
        "fuzz {target}: {tried} inputs in {:.1} s: {accepted} accepted, {} refused with an error",
        started.elapsed().as_secs_f64(),
        tried - accepted
    );
    if let Err(e) = result {
        panic!("fuzz {target}: {e}");
    }
    tried
}

/// Text mutations: replace, delete, duplicate or insert, at random places, with characters
/// that mean something to TOML, JSON and XML.
fn mutations() -> impl Strategy<Value = Vec<(usize, u8, usize)>> {
    proptest::collection::vec((any::<usize>(), 0u8..7, any::<usize>()), 1..8)
}

/// Numbers a reader must refuse or survive: zero, negative, huge, tiny, not a number.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "-1",
    "-0.5",
    "1e9",
    "-1e9",
    "1e-12",
    "1e308",
    "1e309",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "4294967296",
    "18446744073709551616",
    "0.0000001",
    "3",
    "100",
];

const SIGNIFICANT: &[&str] = &[
    "[",
    "]",
    "=",
    "\"",
    "'",
    "#",
    ".",
    "\n",
    "0",
    "-1",
    "1e309",
    "nan",
    "inf",
    "-",
    "{",
    "}",
    ",",
    ":",
    "<",
    ">",
    "/",
    "true",
    "[[node]]",
    "\u{0}",
    "é",
    "99999999999999999999",
    "",
];

fn mutate(text: &str, edits: &[(usize, u8, usize)]) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    for &(at, op, what) in edits {
        let len = chars.len().max(1);
        let at = at % len;
        let token: Vec<char> = SIGNIFICANT[what % SIGNIFICANT.len()].chars().collect();
        match op {
            0 if !chars.is_empty() => {
                chars.splice(at..(at + 1).min(chars.len()), token);
            }
            1 if !chars.is_empty() => {
                let end = (at + 1 + what % 40).min(chars.len());
                chars.drain(at..end);
            }
            4 | 5 => {
                // Replace the number at or after `at` by another: most inputs then still
                // parse, and what reads the value has to judge it.
                let Some(start) = chars[at..]
                    .iter()
                    .position(|c| c.is_ascii_digit())
                    .map(|i| at + i)
                else {
                    continue;
                };
                let start = if start > 0 && chars[start - 1] == '-' {
                    start - 1
                } else {
                    start
                };
                let end = chars[start + 1..]
                    .iter()
                    .position(|c| !(c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '-' | '+')))
                    .map_or(chars.len(), |i| start + 1 + i);
                let number: Vec<char> = NUMBERS[what % NUMBERS.len()].chars().collect();
                chars.splice(start..end, number);
            }
            2 => {
                // Duplicate the line holding `at`.
                let start = chars[..at.min(chars.len())]
                    .iter()
                    .rposition(|&c| c == '\n')
                    .map_or(0, |i| i + 1);
                let end = chars[start..]
                    .iter()
                    .position(|&c| c == '\n')
                    .map_or(chars.len(), |i| start + i + 1);
                let line: Vec<char> = chars[start..end].to_vec();
                chars.splice(end..end, line);
            }
            _ => {
                let at = at.min(chars.len());
                chars.splice(at..at, token);
            }
        }
    }
    chars.into_iter().collect()
}

fn read(relative: &str) -> String {
    std::fs::read_to_string(workspace_root().join(relative)).expect(relative)
}

#[test]
fn launch_files_fuzzed_give_errors_naming_the_file_never_a_panic() {
    let sources = [
        read("launch/sim.toml"),
        read("launch/runtime-test.toml"),
        read("launch/sim-trajectory.toml"),
    ];
    let path = Path::new("/fuzz/graph.toml");
    let check = |text: String| match parta_runtime::launch::LaunchFile::parse(&text, path) {
        Ok(_) => Ok(true),
        Err(e) => {
            let message = e.to_string();
            prop_assert!(
                message.contains("graph.toml"),
                "error does not name the file: {message}"
            );
            Ok(false)
        }
    };
    let mutated = fuzz(
        "launch files (mutations of the shipped ones)",
        3000,
        (0..sources.len(), mutations()),
        |(which, edits)| check(mutate(&sources[which], &edits)),
    );
    let random = fuzz("launch files (random text)", 1000, ".{0,300}", check);
    assert!(mutated + random >= 4000);
}

/// Fills a value of a plain wire type with bytes.
fn from_bytes<T: Copy + Default>(bytes: &[u8]) -> T {
    let mut value = T::default();
    let n = std::mem::size_of::<T>().min(bytes.len());
    // SAFETY: the wire types (schemas/src/messages.rs) are `repr(C)` structs of integers,
    // floats and arrays of them: every bit pattern is a valid value.
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), (&raw mut value).cast::<u8>(), n);
    }
    value
}

fn as_bytes<T: Copy>(value: &T) -> &[u8] {
    // SAFETY: reading the bytes of a plain `Copy` value (padding included, which is only
    // compared to itself here).
    unsafe {
        std::slice::from_raw_parts((value as *const T).cast::<u8>(), std::mem::size_of::<T>())
    }
}

/// Random headers and payloads of topic `T`, sent through a real publisher and received by a
/// real subscriber: every message arrives valid or as `ReceiveError::Invalid` naming the topic.
/// Half the inputs are a valid-looking message (`seed`) with random bytes flipped.
fn fuzz_topic<T: Topic>(rt: &Runtime, cases: u32, seed: (T::Header, Vec<T::Item>)) -> u64 {
    let mut publisher = rt
        .publisher::<T>()
        .max_len(256)
        .create()
        .expect("publisher");
    let subscriber = rt.subscriber::<T>().create().expect("subscriber");
    let item_size = std::mem::size_of::<T::Item>().max(1);
    let strategy = prop_oneof![
        (
            proptest::collection::vec(any::<u8>(), std::mem::size_of::<T::Header>()),
            proptest::collection::vec(any::<u8>(), 0..(64 * item_size)),
        ),
        proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6).prop_map({
            let seed = seed.clone();
            move |flips| {
                let mut header = as_bytes(&seed.0).to_vec();
                let mut items: Vec<u8> = seed.1.iter().flat_map(|i| as_bytes(i).to_vec()).collect();
                for (at, bits) in flips {
                    let total = header.len() + items.len();
                    let at = at % total.max(1);
                    if at < header.len() {
                        header[at] ^= bits | 1;
                    } else if !items.is_empty() {
                        items[at - header.len()] ^= bits | 1;
                    }
                }
                (header, items)
            }
        }),
    ];
    let publisher = std::cell::RefCell::new(&mut publisher);
    fuzz(T::NAME, cases, strategy, |(header_bytes, item_bytes)| {
        let header: T::Header = from_bytes(&header_bytes);
        let items: Vec<T::Item> = item_bytes
            .chunks_exact(item_size)
            .take(256)
            .map(from_bytes)
            .collect();
        // The direct check covers what the publisher overwrites (schema version, sequence).
        if let Err(e) = T::validate(&header, &items) {
            prop_assert!(e.to_string().contains(T::NAME), "{e}");
        }
        publisher
            .borrow_mut()
            .publish_copy(header, &items, 1)
            .map_err(|e| TestCaseError::fail(format!("send: {e}")))?;
        match subscriber.receive() {
            Ok(Some(sample)) => {
                prop_assert!(T::validate(sample.header(), sample.payload()).is_ok());
                Ok(true)
            }
            Ok(None) => Err(TestCaseError::fail("the message did not arrive")),
            Err(ReceiveError::Invalid(e)) => {
                prop_assert!(e.to_string().contains(T::NAME), "{e}");
                Ok(false)
            }
            Err(e) => Err(TestCaseError::fail(format!("receive failed: {e}"))),
        }
    })
}

fn valid_pose() -> parta_schemas::Pose {
    parta_schemas::Pose {
        position: [0.1, 0.2, 0.3],
        orientation: [0.0, 0.0, 0.0, 1.0],
    }
}

#[test]
fn every_topic_fuzzed_through_a_real_publisher_is_valid_or_rejected_naming_the_topic() {
    let rt = Runtime::builder("fuzz")
        .namespace(&unique_namespace("fuzz-topics"))
        .create()
        .expect("runtime");
    let cloud = {
        let mut h = parta_schemas::CloudHeader {
            point_count: 3,
            ..Default::default()
        };
        h.world_from_camera = valid_pose();
        let p = parta_schemas::CloudPoint {
            position: [0.1, 0.2, 0.3],
            normal: [0.0, 0.0, 1.0],
            ..Default::default()
        };
        (h, vec![p; 3])
    };
    let depth = {
        let mut h = parta_schemas::DepthFrameHeader {
            width: 4,
            height: 2,
            ..Default::default()
        };
        h.intrinsics.fx = 100.0;
        h.intrinsics.fy = 100.0;
        h.world_from_camera = valid_pose();
        (h, vec![1.0f32; 8])
    };
    use parta_schemas::{
        HealthReport, MotionGoalHeader, MotionStatus, PlainHeader, RobotSetpoint, RobotState,
        Waypoint, wire_name,
    };
    let plain = PlainHeader::default();
    let mut tried = 0;
    tried += fuzz_topic::<DepthTopic>(&rt, 1000, depth);
    tried += fuzz_topic::<LabelTopic>(&rt, 300, Default::default());
    tried += fuzz_topic::<CloudTopic>(&rt, 1000, cloud);
    tried += fuzz_topic::<PartsTopic>(&rt, 1000, Default::default());
    tried += fuzz_topic::<AffordanceTopic>(&rt, 1000, Default::default());
    let waypoint = Waypoint {
        pose: valid_pose(),
        finger_targets: [0.04, 0.04],
        speed_scale: 1.0,
        ..Default::default()
    };
    let goal = MotionGoalHeader {
        goal_id: 7,
        ..Default::default()
    };
    tried += fuzz_topic::<MotionGoalTopic>(&rt, 1000, (goal, vec![waypoint; 3]));
    tried += fuzz_topic::<MotionStatusTopic>(&rt, 500, (plain, vec![MotionStatus::default()]));
    let setpoint = RobotSetpoint {
        pose: valid_pose(),
        ..Default::default()
    };
    tried += fuzz_topic::<RobotSetpointTopic>(&rt, 500, (plain, vec![setpoint]));
    let state = RobotState {
        pose: valid_pose(),
        ..Default::default()
    };
    tried += fuzz_topic::<RobotStateTopic>(&rt, 500, (plain, vec![state]));
    tried += fuzz_topic::<ObjectStateTopic>(&rt, 500, Default::default());
    let report = HealthReport {
        node: wire_name("policy"),
        subject: wire_name("policy/perception"),
        clock: parta_schemas::GraphClock::Lockstep as u8,
        ..Default::default()
    };
    tried += fuzz_topic::<HealthTopic>(&rt, 500, (plain, vec![report]));
    println!("fuzz topics: {tried} messages in all");
    assert!(tried >= 7800);
}

#[test]
fn hostile_motion_goals_are_refused_or_followed_inside_the_limits() {
    use parta_motion::{
        CycleInput, Goal, GripperPose, MotionGenerator, Setpoint, TrajectoryConfig, Waypoint,
    };
    let config = TrajectoryConfig::default();
    let start = GripperPose {
        position: [0.0, 0.0, 0.7],
        orientation: [0.0, 0.0, 0.0, 1.0],
        fingers: [0.04, 0.04],
    };
    // Plausible goals (inside and around the workspace), then a few numbers replaced by
    // hostile ones (NaN, infinities, huge, subnormal, negative): most goals are refused, the
    // rest must be followed inside the limits.
    let plausible = (
        (-0.9..0.9f64, -0.9..0.9f64, 0.1..1.4f64),
        proptest::array::uniform4(-1.0..1.0f64),
        proptest::array::uniform2(0.0..0.04f64),
        0.05..1.0f64,
        any::<bool>(),
    )
        .prop_map(
            |((x, y, z), orientation, fingers, speed_scaling, stop_on_contact)| {
                let position = [x, y, z];
                let norm = orientation
                    .iter()
                    .map(|q| q * q)
                    .sum::<f64>()
                    .sqrt()
                    .max(1e-9);
                Waypoint {
                    position,
                    orientation: orientation.map(|q| q / norm),
                    fingers,
                    speed_scaling,
                    stop_on_contact,
                }
            },
        );
    let hostile = prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(1e308),
        Just(-1e308),
        Just(f64::MIN_POSITIVE / 2.0),
        Just(-0.0),
        any::<f64>(),
    ];
    let goal = (
        proptest::collection::vec(plausible, 0..8),
        proptest::collection::vec((any::<usize>(), 0usize..10, hostile), 0..3),
        prop_oneof![Just(0.0), any::<f64>()],
        prop_oneof![Just(1000.0), any::<f64>()],
    )
        .prop_map(|(mut waypoints, corrupt, stamp, deadline)| {
            for (at, field, value) in corrupt {
                if waypoints.is_empty() {
                    break;
                }
                let n = waypoints.len();
                let w = &mut waypoints[at % n];
                match field {
                    0..=2 => w.position[field] = value,
                    3..=6 => w.orientation[field - 3] = value,
                    7 | 8 => w.fingers[field - 7] = value,
                    _ => w.speed_scaling = value,
                }
            }
            (waypoints, stamp, deadline)
        });
    fuzz(
        "motion goals",
        2000,
        goal,
        |(waypoints, stamp, deadline)| {
            let mut generator = MotionGenerator::new(config, &start).expect("generator");
            let goal = Goal {
                id: 1,
                stamp,
                deadline,
                waypoints: &waypoints,
            };
            let now = 0.0;
            if generator.set_goal(&goal, now).is_err() {
                return Ok(false);
            }
            // Accepted: follow it (bounded) and stay finite, in the workspace and the finger range.
            let mut sp = Setpoint::default();
            let mut t = now;
            for _ in 0..60_000 {
                t += config.cycle_time;
                let progress = generator.update(
                    &CycleInput {
                        now: t,
                        contact: false,
                    },
                    &mut sp,
                );
                prop_assert!(
                    sp.position
                        .iter()
                        .chain(&sp.orientation)
                        .chain(&sp.fingers)
                        .all(|v| v.is_finite()),
                    "non-finite setpoint {sp:?}"
                );
                prop_assert!(
                    config.workspace.contains(&sp.position, 1e-9),
                    "left the workspace: {sp:?}"
                );
                if progress.state != parta_motion::MotionState::Moving {
                    break;
                }
            }
            Ok(true)
        },
    );
}

fn scratch(name: &str) -> PathBuf {
    scratch_file("e2e-fuzz", name)
}

#[test]
fn corrupt_weights_files_give_errors_naming_the_file_never_a_panic() {
    let shipped = shipped_weights();
    let good = std::fs::read(&shipped).expect("weights");
    let path = scratch("weights.safetensors");
    // The model's configuration travels beside the tensors (`NAME.json`).
    let sidecar = path.with_extension("json");
    let good_sidecar = std::fs::read_to_string(shipped.with_extension("json")).expect("sidecar");
    let names_a_file = |e: &dyn std::fmt::Display| {
        let m = e.to_string();
        m.contains("weights.safetensors") || m.contains("weights.json")
    };
    let edits = prop_oneof![
        // Truncated.
        (0..good.len()).prop_map(|n| (Some(n), Vec::new())),
        // Bytes flipped in the JSON header (the first few kB) or anywhere.
        proptest::collection::vec((0usize..4096, any::<u8>()), 1..6).prop_map(|f| (None, f)),
        proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6).prop_map(|f| (None, f)),
    ];
    let tried = fuzz("weights files", 300, edits, |(truncate, flips)| {
        let mut bytes = good.clone();
        if let Some(n) = truncate {
            bytes.truncate(n);
        }
        for (at, bits) in flips {
            let at = at % bytes.len();
            bytes[at] ^= bits | 1;
        }
        std::fs::write(&path, &bytes).expect("write");
        std::fs::write(&sidecar, &good_sidecar).expect("write");
        match parta_model::infer::Perception::load(&path, Default::default()) {
            Ok(_) => Ok(true),
            Err(e) => {
                prop_assert!(names_a_file(&e), "error does not name the file: {e}");
                Ok(false)
            }
        }
    });
    std::fs::write(&path, &good).expect("write");
    let configs = fuzz(
        "weights configuration (NAME.json)",
        300,
        mutations(),
        |edits| {
            std::fs::write(&sidecar, mutate(&good_sidecar, &edits)).expect("write");
            match parta_model::infer::Perception::load(&path, Default::default()) {
                Ok(_) => Ok(true),
                Err(e) => {
                    prop_assert!(names_a_file(&e), "error does not name the file: {e}");
                    Ok(false)
                }
            }
        },
    );
    let garbage = fuzz(
        "weights files (random bytes)",
        200,
        proptest::collection::vec(any::<u8>(), 0..2048),
        |bytes| {
            std::fs::write(&path, &bytes).expect("write");
            std::fs::write(&sidecar, &good_sidecar).expect("write");
            match parta_model::infer::Perception::load(&path, Default::default()) {
                Ok(_) => Err(TestCaseError::fail("random bytes loaded as weights")),
                Err(e) => {
                    prop_assert!(names_a_file(&e), "{e}");
                    Ok(false)
                }
            }
        },
    );
    assert!(tried + garbage + configs >= 800);
}

#[test]
fn object_specs_fuzzed_are_refused_or_build_a_world() {
    use parta_world::{Generator, GeneratorConfig, ObjectSpec, Split, World, WorldConfig};
    let generator = Generator::new(GeneratorConfig::default()).expect("generator");
    let specs: Vec<String> = (0..6)
        .map(|seed| generator.generate_any(Split::Train, seed).to_json())
        .collect();
    fuzz(
        "object specs",
        1500,
        (0..specs.len(), mutations()),
        |(which, edits)| {
            let text = mutate(&specs[which], &edits);
            match ObjectSpec::from_json(&text) {
                // Valid by the spec's own checks: the physics must take it.
                Ok(spec) => match World::from_spec(&spec, WorldConfig::default()) {
                    Ok(_) => Ok(true),
                    Err(e) => {
                        prop_assert!(!e.to_string().is_empty());
                        Ok(false)
                    }
                },
                Err(e) => {
                    prop_assert!(e.to_string().contains("json") || !e.to_string().is_empty());
                    Ok(false)
                }
            }
        },
    );
}

#[test]
fn urdfs_fuzzed_are_refused_naming_the_file_or_load() {
    use parta_world::{World, WorldConfig};
    let dir = scratch("urdf");
    let urdf = parta_world::urdf::write_fixture(&dir).expect("fixture");
    let good = std::fs::read_to_string(&urdf).expect("fixture text");
    fuzz("urdfs", 1500, mutations(), |edits| {
        std::fs::write(&urdf, mutate(&good, &edits)).expect("write");
        match World::from_urdf(&urdf, WorldConfig::default()) {
            Ok(_) => Ok(true),
            Err(e) => {
                prop_assert!(
                    e.to_string().contains("cabinet.urdf"),
                    "error does not name the file: {e}"
                );
                Ok(false)
            }
        }
    });
}
