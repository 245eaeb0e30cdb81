//! Publish-subscribe through parta-runtime in one process (the two-process path is covered by
//! the launched test graph in tests/): delivery in place, stamps, validation of what arrives,
//! size limits, loss accounting, namespaces, deadlines and health reports.

use std::time::Duration;

use iceoryx2::prelude::*;
use parta_runtime::{DeadlineMonitor, HealthReporter, ReceiveError, Runtime, SendError, now_ns};
use parta_schemas::topics::{CloudTopic, HealthTopic, RobotStateTopic};
use parta_schemas::{
    CloudHeader, CloudPoint, HealthKind, MessageHeader, PlainHeader, RobotState, SCHEMA_VERSION,
    Topic, ValidationError, name_from_wire,
};

fn runtime(test: &str) -> Runtime {
    Runtime::builder(test)
        .namespace(&format!("parta-test/{test}-{}", std::process::id()))
        .create()
        .expect("runtime")
}

fn point(x: f32) -> CloudPoint {
    CloudPoint {
        position: [x, 0.0, 1.0],
        normal: [0.0, 0.0, 1.0],
        ..Default::default()
    }
}

fn cloud_header(n: usize) -> CloudHeader {
    CloudHeader {
        point_count: n as u32,
        ..Default::default()
    }
}

#[test]
fn delivers_payload_in_place_with_stamped_header() {
    let rt = runtime("roundtrip");
    let mut publisher = rt
        .publisher::<CloudTopic>()
        .max_len(1000)
        .create()
        .expect("pub");
    let subscriber = rt.subscriber::<CloudTopic>().create().expect("sub");

    let origin = now_ns();
    let mut sample = publisher.loan_uninit(1000).expect("loan");
    *sample.user_header_mut() = cloud_header(1000);
    let sample = sample.write_from_fn(|i| point(i as f32));
    assert_eq!(publisher.send(sample, origin).expect("send"), 1);

    let received = subscriber.receive().expect("receive").expect("a message");
    let message = received.header().message;
    assert_eq!(message.schema_version, SCHEMA_VERSION);
    assert_eq!(message.sequence, 0);
    assert_eq!(message.origin_stamp_ns, origin);
    assert!(message.publish_stamp_ns >= origin);
    assert_eq!(received.payload().len(), 1000);
    assert_eq!(received.payload()[999].position[0], 999.0);
    assert!(received.hop_ns() < 1_000_000_000);
    drop(received);
    let stats = subscriber.stats();
    assert_eq!((stats.received, stats.lost, stats.invalid), (1, 0, 0));
    assert_eq!(stats.hop.count, 1);
    assert!(subscriber.receive().expect("receive").is_none());
}

#[test]
fn oversized_message_is_refused_naming_the_topic() {
    let rt = runtime("oversized");
    let mut publisher = rt
        .publisher::<CloudTopic>()
        .max_len(16)
        .create()
        .expect("pub");
    let Err(err) = publisher.loan_uninit(17) else {
        panic!("a loan of 17 > 16 items was granted");
    };
    assert!(matches!(
        err,
        SendError::TooLarge {
            topic: "perception/cloud",
            len: 17,
            max: 16
        }
    ));
    assert!(err.to_string().contains("perception/cloud"), "{err}");
    // Nothing was consumed: a fitting message still goes out with sequence 0.
    let subscriber = rt.subscriber::<CloudTopic>().create().expect("sub");
    publisher
        .publish_copy(cloud_header(1), &[point(1.0)], now_ns())
        .expect("fits");
    let got = subscriber.receive().expect("ok").expect("message");
    assert_eq!(got.header().message.sequence, 0);
}

/// A publisher that bypasses parta's stamping, as a foreign or buggy peer would.
fn raw_cloud_publisher(
    rt: &Runtime,
) -> iceoryx2::port::publisher::Publisher<parta_runtime::Ipc, [CloudPoint], CloudHeader> {
    let name = ServiceName::new(&rt.service_name(CloudTopic::NAME)).expect("name");
    rt.node()
        .service_builder(&name)
        .publish_subscribe::<[CloudPoint]>()
        .user_header::<CloudHeader>()
        .open()
        .expect("open existing service")
        .publisher_builder()
        .initial_max_slice_len(8)
        .create()
        .expect("raw publisher")
}

#[test]
fn invalid_messages_are_dropped_with_a_typed_error_and_the_next_one_flows() {
    let rt = runtime("invalid");
    let subscriber = rt.subscriber::<CloudTopic>().create().expect("sub");
    let raw = raw_cloud_publisher(&rt);
    let send_raw = |header: CloudHeader, points: &[CloudPoint]| {
        let sample = raw.loan_slice_uninit(points.len()).expect("loan");
        let mut sample = sample.write_from_slice(points);
        *sample.user_header_mut() = header;
        sample.send().expect("send");
    };

    let expect_invalid = || match subscriber.receive() {
        Err(ReceiveError::Invalid(e)) => e,
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("invalid message was delivered"),
    };

    let mut wrong_version = cloud_header(1);
    wrong_version.message = MessageHeader::new(0, 0, now_ns());
    wrong_version.message.schema_version = SCHEMA_VERSION + 7;
    send_raw(wrong_version, &[point(0.0)]);
    assert!(
        matches!(expect_invalid(), ValidationError::SchemaVersion { found, .. } if found == SCHEMA_VERSION + 7)
    );

    let mut nan = cloud_header(2);
    nan.message = MessageHeader::new(1, 0, now_ns());
    send_raw(nan, &[point(0.0), point(f32::NAN)]);
    assert!(matches!(
        expect_invalid(),
        ValidationError::NonFinite {
            field: "position",
            index: 1,
            ..
        }
    ));

    let mut miscounted = cloud_header(5);
    miscounted.message = MessageHeader::new(2, 0, now_ns());
    send_raw(miscounted, &[point(0.0)]);
    assert!(matches!(
        expect_invalid(),
        ValidationError::LengthMismatch {
            field: "point_count",
            ..
        }
    ));

    let mut empty = cloud_header(0);
    empty.message = MessageHeader::new(3, 0, now_ns());
    send_raw(empty, &[]);
    assert!(matches!(expect_invalid(), ValidationError::Empty { .. }));

    let mut good = cloud_header(1);
    good.message = MessageHeader::new(4, 0, now_ns());
    send_raw(good, &[point(2.5)]);
    let next = subscriber
        .receive()
        .expect("ok")
        .expect("good message after bad ones");
    assert_eq!(next.payload()[0].position[0], 2.5);
    let stats = subscriber.stats();
    assert_eq!(stats.invalid, 4);
    // Rejected messages arrived: they are not also counted as lost.
    assert_eq!(stats.lost, 0);
}

#[test]
fn receive_latest_skips_stale_frames_and_overflow_counts_as_lost() {
    let rt = runtime("latest");
    let mut publisher = rt.publisher::<RobotStateTopic>().create().expect("pub");
    let subscriber = rt.subscriber::<RobotStateTopic>().create().expect("sub");
    for _ in 0..3 {
        publisher
            .publish_copy(PlainHeader::default(), &[RobotState::default()], now_ns())
            .expect("send");
    }
    let newest = subscriber.receive_latest().expect("ok").expect("message");
    assert_eq!(newest.header().message.sequence, 2);
    drop(newest);
    assert_eq!(subscriber.stats().skipped, 2);
    assert_eq!(subscriber.stats().lost, 0);

    // The queue holds 4: of 10 more, the oldest 6 are overwritten and never seen.
    for _ in 0..10 {
        publisher
            .publish_copy(PlainHeader::default(), &[RobotState::default()], now_ns())
            .expect("send");
    }
    let mut sequences = Vec::new();
    while let Some(m) = subscriber.receive().expect("ok") {
        sequences.push(m.header().message.sequence);
    }
    assert_eq!(sequences, [9, 10, 11, 12]);
    assert_eq!(subscriber.stats().lost, 6);
}

#[test]
fn a_newest_only_subscriber_counts_overwritten_messages_as_skipped() {
    let rt = runtime("newest-only");
    let mut publisher = rt.publisher::<RobotStateTopic>().create().expect("pub");
    let subscriber = rt
        .subscriber::<RobotStateTopic>()
        .newest_only()
        .create()
        .expect("sub");
    let send = |publisher: &mut parta_runtime::Publisher<RobotStateTopic>| {
        publisher
            .publish_copy(PlainHeader::default(), &[RobotState::default()], now_ns())
            .expect("send")
    };
    send(&mut publisher);
    assert!(subscriber.receive_latest().expect("ok").is_some());
    // 10 more into a queue of 4: 6 overwritten, 3 superseded, the newest taken.
    for _ in 0..10 {
        send(&mut publisher);
    }
    let newest = subscriber.receive_latest().expect("ok").expect("message");
    assert_eq!(newest.header().message.sequence, 10);
    let stats = subscriber.stats();
    assert_eq!((stats.lost, stats.skipped, stats.received), (0, 9, 5));
}

#[test]
fn namespaces_keep_graphs_apart() {
    let a = runtime("ns-a");
    let b = runtime("ns-b");
    let mut publisher = a.publisher::<RobotStateTopic>().create().expect("pub");
    let in_b = b.subscriber::<RobotStateTopic>().create().expect("sub");
    let in_a = a.subscriber::<RobotStateTopic>().create().expect("sub");
    publisher
        .publish_copy(PlainHeader::default(), &[RobotState::default()], now_ns())
        .expect("send");
    assert!(in_b.receive().expect("ok").is_none());
    assert!(in_a.receive().expect("ok").is_some());
}

#[test]
fn waitset_wakes_on_data_and_reports_missed_deadlines() {
    let rt = runtime("deadline");
    let mut publisher = rt.publisher::<RobotStateTopic>().create().expect("pub");
    let subscriber = rt.subscriber::<RobotStateTopic>().create().expect("sub");
    let events = parta_runtime::EventLoop::new().expect("event loop");
    let states = events
        .on_message_within(&subscriber, Duration::from_millis(30))
        .expect("attach");
    let give_up = events.every(Duration::from_secs(2)).expect("attach");

    publisher
        .publish_copy(PlainHeader::default(), &[RobotState::default()], now_ns())
        .expect("send");
    let mut seen = Vec::new();
    let mut monitor = parta_runtime::DeadlineMonitor::new(None);
    let stopped = events
        .run(None, |woken| {
            if woken.by(&states) {
                while subscriber.next_valid(&mut monitor).is_some() {
                    seen.push("data");
                }
            }
            if woken.missed(&states) {
                seen.push("missed");
                return CallbackProgression::Stop;
            }
            if woken.by(&give_up) {
                seen.push("gave up");
                return CallbackProgression::Stop;
            }
            CallbackProgression::Continue
        })
        .expect("run");
    assert_eq!(stopped, parta_runtime::Stopped::ByHandler);
    assert_eq!(
        seen,
        ["data", "missed"],
        "the message, then the deadline with nothing"
    );
}

#[test]
fn event_loop_stops_on_the_stop_flag_and_names_its_topic_in_errors() {
    let rt = runtime("stop-flag");
    let subscriber = rt.subscriber::<RobotStateTopic>().create().expect("sub");
    let events = parta_runtime::EventLoop::new().expect("event loop");
    let _states = events.on_message(&subscriber).expect("attach");
    let tick = events.every(Duration::from_millis(5)).expect("attach");
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut ticks = 0;
    let stopped = events
        .run(Some(&stop), |woken| {
            if woken.by(&tick) {
                ticks += 1;
                if ticks == 3 {
                    stop.store(true, std::sync::atomic::Ordering::Relaxed);
                }
            }
            CallbackProgression::Continue
        })
        .expect("run");
    assert_eq!((stopped, ticks), (parta_runtime::Stopped::StopFlag, 3));
    // The same subscriber twice is refused, naming the topic.
    let e = events
        .on_message(&subscriber)
        .err()
        .expect("attached twice");
    assert!(
        e.to_string().contains("robot/state"),
        "the error names the topic: {e}"
    );
}

#[test]
fn deadline_monitor_publishes_misses_on_health() {
    let rt = runtime("health");
    let health = rt.subscriber::<HealthTopic>().create().expect("sub");
    let mut monitor = DeadlineMonitor::new(Some(HealthReporter::new(&rt).expect("reporter")));
    monitor.missed("camera/depth", Duration::from_millis(50));
    monitor.missed("camera/depth", Duration::from_millis(50));
    assert_eq!(monitor.misses(), 2);
    let mut last = None;
    while let Some(report) = health.receive().expect("ok") {
        last = Some(report.payload()[0]);
    }
    let report = last.expect("a health report");
    assert_eq!(report.kind, HealthKind::DeadlineMiss as u8);
    assert_eq!(report.deadline_misses, 2);
    assert_eq!(name_from_wire(&report.node), Ok("health"));
    assert_eq!(name_from_wire(&report.subject), Ok("camera/depth"));
    assert_eq!(report.pid, std::process::id());
}

#[test]
fn bad_settings_and_names_are_clear_errors() {
    let ns = format!("parta-test/settings-{}", std::process::id());
    let err = Runtime::builder("settings")
        .namespace(&ns)
        .settings("rate_hz = ")
        .create()
        .err()
        .expect("broken TOML");
    assert!(err.to_string().contains("PARTA_SETTINGS"), "{err}");

    let err = Runtime::builder("x")
        .namespace("/leading")
        .create()
        .err()
        .expect("bad namespace");
    assert!(err.to_string().contains("/leading"), "{err}");

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Settings {
        rate_hz: f64,
    }
    let rt = Runtime::builder("settings")
        .namespace(&ns)
        .settings("rate_hx = 3.0")
        .create()
        .expect("rt");
    let err = rt.settings::<Settings>().expect_err("misspelled key");
    assert!(err.to_string().contains("rate_hx"), "{err}");
}
