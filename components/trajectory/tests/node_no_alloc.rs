//! The trajectory node's control loop makes no heap allocation of its own in steady state:
//! ticks, queue polls, generator updates, setpoint and status publishing, watchdogs, while a
//! goal runs. Its own binary (`harness = false`); only allocations on the node's thread are
//! counted, and only inside the measuring window (after the goal started).
//!
//! iceoryx2 0.10 itself allocates one small `Rc` per loaned sample
//! (`ChunkMutInnerSharedState`, in `Publisher::loan_slice_uninit`), so the count must equal
//! the number of messages the node published in the window (setpoints, statuses, health
//! reports, told apart by their publish stamps), give or take one at each edge of the window.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use parta_runtime::{Runtime, now_ns};
use parta_schemas::topics::{
    HealthTopic, MotionGoalTopic, MotionStatusTopic, RobotSetpointTopic, RobotStateTopic,
};
use parta_schemas::{MotionGoalHeader, MotionState, PlainHeader, Pose, RobotState, Waypoint};
use parta_trajectory::node::TrajectorySettings;

struct Counting;

static MEASURING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static NODE_THREAD: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if MEASURING.load(Ordering::Relaxed) && NODE_THREAD.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator; counting touches only atomics and a
// const-initialised thread-local (no allocation inside the allocator).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

fn main() {
    let namespace = format!("parta-test/traj-no-alloc-{}", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let node = {
        let (namespace, stop) = (namespace.clone(), stop.clone());
        std::thread::spawn(move || {
            NODE_THREAD.with(|t| t.set(true));
            let rt = Runtime::builder("trajectory")
                .namespace(&namespace)
                .create()
                .expect("runtime");
            let settings = TrajectorySettings {
                // This checks allocation, not timing: a loaded machine must not abort the goal.
                max_late_cycles: 1000,
                ..TrajectorySettings::default()
            };
            parta_trajectory::node::run(&rt, &settings, Some(&stop)).expect("node")
        })
    };

    let rt = Runtime::builder("driver")
        .namespace(&namespace)
        .create()
        .expect("runtime");
    let mut states = rt.publisher::<RobotStateTopic>().create().expect("pub");
    let mut goals = rt.publisher::<MotionGoalTopic>().create().expect("pub");
    let setpoints = rt
        .subscriber::<RobotSetpointTopic>()
        .polling()
        .create()
        .expect("sub");
    let status = rt.subscriber::<MotionStatusTopic>().create().expect("sub");
    let health = rt.subscriber::<HealthTopic>().create().expect("sub");
    let mut robot = RobotState {
        pose: Pose {
            position: [0.3, 0.0, 0.5],
            orientation: [0.0, 0.0, 0.0, 1.0],
        },
        finger_positions: [0.04, 0.04],
        ..Default::default()
    };
    let goal = [Waypoint {
        pose: Pose {
            position: [-0.5, 0.4, 0.9],
            orientation: [0.0, 0.0, 0.0, 1.0],
        },
        finger_targets: [0.01, 0.01],
        speed_scale: 0.3,
        ..Default::default()
    }];

    let start = Instant::now();
    let mut sent_goal = false;
    let mut running_since = None;
    let mut window = None;
    let mut window_ns = (u64::MAX, u64::MAX);
    let mut published_in_window = 0u64;
    let mut setpoint_count_in_window = 0u64;
    let in_window = |stamp: u64, w: (u64, u64)| w.0 <= stamp && stamp <= w.1;
    // Messages overwritten in a queue before the driver saw them were loaned all the same.
    let lost = || setpoints.stats().lost + status.stats().lost + health.stats().lost;
    let mut lost_at_start = 0;
    while start.elapsed() < Duration::from_secs(15) {
        robot.driver_time_ns = now_ns();
        states
            .publish_copy(PlainHeader::default(), &[robot], now_ns())
            .expect("state");
        while let Some(sp) = setpoints.receive().expect("setpoint") {
            robot.pose = sp.payload()[0].pose;
            robot.finger_positions = sp.payload()[0].finger_positions;
            if in_window(sp.header().message.publish_stamp_ns, window_ns) {
                setpoint_count_in_window += 1;
                published_in_window += 1;
            }
            if !sent_goal {
                let header = MotionGoalHeader {
                    goal_id: 1,
                    ..Default::default()
                };
                goals.publish_copy(header, &goal, now_ns()).expect("goal");
                sent_goal = true;
            }
        }
        while let Some(h) = health.receive().expect("health") {
            published_in_window +=
                u64::from(in_window(h.header().message.publish_stamp_ns, window_ns));
        }
        while let Some(s) = status.receive().expect("status") {
            published_in_window +=
                u64::from(in_window(s.header().message.publish_stamp_ns, window_ns));
            let s = s.payload()[0];
            if s.goal_id == 1 && s.state == MotionState::Running as u8 && running_since.is_none() {
                running_since = Some(Instant::now());
            }
            assert_ne!(
                s.state,
                MotionState::Aborted as u8,
                "goal aborted (reason {})",
                s.reason
            );
        }
        // Measure for 1 s, starting 200 ms after the goal started running.
        if let Some(since) = running_since {
            if window.is_none() && since.elapsed() > Duration::from_millis(200) {
                MEASURING.store(true, Ordering::SeqCst);
                window = Some(Instant::now());
                window_ns = (now_ns(), u64::MAX);
                lost_at_start = lost();
            }
            if window.is_some_and(|w| w.elapsed() > Duration::from_secs(1))
                && window_ns.1 == u64::MAX
            {
                window_ns.1 = now_ns();
                MEASURING.store(false, Ordering::SeqCst);
            }
            // Collect what was published inside the window for a while longer.
            if window.is_some_and(|w| w.elapsed() > Duration::from_millis(1100)) {
                break;
            }
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    MEASURING.store(false, Ordering::SeqCst);
    let lost_in_window = lost() - lost_at_start;
    published_in_window += lost_in_window;
    stop.store(true, Ordering::SeqCst);
    let report = node.join().expect("node thread");
    assert!(
        window.is_some(),
        "the goal never ran long enough to measure"
    );
    assert!(
        setpoint_count_in_window > 500,
        "{setpoint_count_in_window} setpoints in the window"
    );
    let allocations = ALLOCATIONS.load(Ordering::SeqCst);
    println!(
        "node thread: {allocations} allocations, {published_in_window} messages published \
         ({setpoint_count_in_window} setpoints received, {lost_in_window} overwritten) in the \
         window ({report})"
    );
    assert!(
        allocations.abs_diff(published_in_window) <= 2,
        "the control loop allocated {allocations} times for {published_in_window} loans"
    );
}
