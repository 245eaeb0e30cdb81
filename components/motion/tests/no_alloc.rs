//! Proves that the generator's cycle (`update`) and its event calls (`set_goal`, `brake`) make no
//! heap allocation, neither in Rust nor in the C++ Ruckig code.
//!
//! Two counters:
//! - a counting `#[global_allocator]` (every Rust allocation);
//! - `malloc`, `calloc`, `realloc`, `posix_memalign`, `aligned_alloc` and `memalign` defined in
//!   this executable, forwarding to glibc's `__libc_*` entry points. The executable's definitions
//!   interpose the C library's for the whole process, so C++ `operator new` (in libstdc++) is
//!   counted too. The test first checks that this interposition is live: constructing the
//!   generator must show its two C++ `new`s.
//!
//! Its own test binary (`harness = false`): no test-harness threads allocate while it measures.

use std::alloc::{GlobalAlloc, Layout, System};
use std::ffi::{c_int, c_void};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use parta_motion::{
    BrakeReason, CycleInput, Goal, GripperPose, MotionGenerator, MotionState, Setpoint,
    TrajectoryConfig, Waypoint,
};

static RUST_ALLOCS: AtomicUsize = AtomicUsize::new(0);
static C_ALLOCS: AtomicUsize = AtomicUsize::new(0);
static ARMED: AtomicBool = AtomicBool::new(false);

struct Counting;

// SAFETY: forwards to `System`, only adds a counter.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        RUST_ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        RUST_ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        RUST_ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

unsafe extern "C" {
    fn __libc_malloc(size: usize) -> *mut c_void;
    fn __libc_calloc(n: usize, size: usize) -> *mut c_void;
    fn __libc_realloc(ptr: *mut c_void, size: usize) -> *mut c_void;
    fn __libc_memalign(align: usize, size: usize) -> *mut c_void;
}

fn count_c() {
    C_ALLOCS.fetch_add(1, Ordering::Relaxed);
}

/// # Safety
/// C `malloc` contract.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn malloc(size: usize) -> *mut c_void {
    count_c();
    unsafe { __libc_malloc(size) }
}

/// # Safety
/// C `calloc` contract.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn calloc(n: usize, size: usize) -> *mut c_void {
    count_c();
    unsafe { __libc_calloc(n, size) }
}

/// # Safety
/// C `realloc` contract.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn realloc(ptr: *mut c_void, size: usize) -> *mut c_void {
    count_c();
    unsafe { __libc_realloc(ptr, size) }
}

/// # Safety
/// C `memalign` contract.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn memalign(align: usize, size: usize) -> *mut c_void {
    count_c();
    unsafe { __libc_memalign(align, size) }
}

/// # Safety
/// C `aligned_alloc` contract.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn aligned_alloc(align: usize, size: usize) -> *mut c_void {
    count_c();
    unsafe { __libc_memalign(align, size) }
}

/// # Safety
/// C `posix_memalign` contract.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn posix_memalign(out: *mut *mut c_void, align: usize, size: usize) -> c_int {
    count_c();
    let p = unsafe { __libc_memalign(align, size) };
    if p.is_null() {
        return 12; // ENOMEM
    }
    unsafe { *out = p };
    0
}

fn counts() -> (usize, usize) {
    (
        RUST_ALLOCS.load(Ordering::SeqCst),
        C_ALLOCS.load(Ordering::SeqCst),
    )
}

fn wp(position: [f64; 3], orientation: [f64; 4], fingers: [f64; 2]) -> Waypoint {
    Waypoint {
        position,
        orientation,
        fingers,
        ..Waypoint::default()
    }
}

struct Rig {
    generator: MotionGenerator,
    setpoint: Setpoint,
    now: f64,
    cycles: usize,
}

impl Rig {
    fn cycles(&mut self, n: usize, contact: bool) -> MotionState {
        let mut state = MotionState::Idle;
        for _ in 0..n {
            self.now += 0.001;
            self.cycles += 1;
            let input = CycleInput {
                now: self.now,
                contact,
            };
            state = self.generator.update(&input, &mut self.setpoint).state;
        }
        state
    }

    fn until_rest(&mut self, max: usize) -> MotionState {
        for _ in 0..max {
            let state = self.cycles(1, false);
            if matches!(
                state,
                MotionState::Done | MotionState::Stopped(_) | MotionState::Idle
            ) {
                return state;
            }
        }
        self.generator.progress().state
    }
}

fn main() {
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let start = GripperPose {
        position: [0.3, 0.0, 0.5],
        orientation: [0.0, 0.0, 0.0, 1.0],
        fingers: [0.04, 0.04],
    };
    // Goals as plain arrays: built before measuring, like a received message.
    let goal_a = [
        wp([0.45, 0.1, 0.4], [s, 0.0, 0.0, s], [0.04, 0.04]),
        wp([0.5, 0.1, 0.35], [s, 0.0, 0.0, s], [0.01, 0.01]),
        wp([0.3, 0.1, 0.35], [0.0, 0.0, s, s], [0.01, 0.01]),
    ];
    let goal_b = [
        wp([0.1, -0.3, 0.7], [0.0, s, 0.0, s], [0.03, 0.03]),
        wp([0.2, -0.2, 0.6], [0.0, 0.0, 0.0, 1.0], [0.02, 0.02]),
    ];
    let mut goal_c = [wp([0.6, 0.2, 0.3], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0])];
    goal_c[0].stop_on_contact = true;

    let (r0, c0) = counts();
    let generator = match MotionGenerator::new(TrajectoryConfig::default(), &start) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("no_alloc: cannot create generator: {e}");
            std::process::exit(1);
        }
    };
    let (r1, c1) = counts();
    // Interposition check: the two C++ `new PartaRuckig` calls must have been seen.
    if c1 - c0 < 2 {
        eprintln!(
            "no_alloc: malloc interposition is not active ({} C calls)",
            c1 - c0
        );
        std::process::exit(1);
    }
    println!(
        "no_alloc: construction made {} Rust and {} C/C++ allocations (expected, once)",
        r1 - r0,
        c1 - c0
    );

    let mut rig = Rig {
        generator,
        setpoint: Setpoint::default(),
        now: 0.0,
        cycles: 0,
    };
    let mut failures = Vec::with_capacity(16);
    let mut states = Vec::with_capacity(16);
    // Warm up: a few cycles so lazily initialized runtime state (if any) is in place.
    rig.cycles(10, false);

    ARMED.store(true, Ordering::SeqCst);
    let (r_start, c_start) = counts();

    // 1. Goal A; preempt it with goal B in its second segment.
    let now = rig.now;
    let ok_a = rig
        .generator
        .set_goal(
            &Goal {
                id: 1,
                stamp: now,
                deadline: now + 30.0,
                waypoints: &goal_a,
            },
            now,
        )
        .is_ok();
    rig.cycles(1500, false);
    let segment_at_preempt = rig.generator.progress().segment;
    let now = rig.now;
    let ok_b = rig
        .generator
        .set_goal(
            &Goal {
                id: 2,
                stamp: now,
                deadline: now + 30.0,
                waypoints: &goal_b,
            },
            now,
        )
        .is_ok();
    // 2. Brake mid-motion, run to the stop.
    rig.cycles(300, false);
    rig.generator.brake(BrakeReason::Requested);
    let after_brake = rig.until_rest(20_000);
    // 3. Goal B again, to the end.
    let now = rig.now;
    let ok_b2 = rig
        .generator
        .set_goal(
            &Goal {
                id: 3,
                stamp: now,
                deadline: now + 30.0,
                waypoints: &goal_b,
            },
            now,
        )
        .is_ok();
    let after_b = rig.until_rest(60_000);
    // 4. Goal C with contact mid-way (stop on contact), then a deadline miss.
    let now = rig.now;
    let ok_c = rig
        .generator
        .set_goal(
            &Goal {
                id: 4,
                stamp: now,
                deadline: now + 30.0,
                waypoints: &goal_c,
            },
            now,
        )
        .is_ok();
    rig.cycles(400, false);
    rig.cycles(1, true);
    let after_contact = rig.until_rest(20_000);
    let now = rig.now;
    let ok_a2 = rig
        .generator
        .set_goal(
            &Goal {
                id: 5,
                stamp: now,
                deadline: now + 0.3,
                waypoints: &goal_a,
            },
            now,
        )
        .is_ok();
    let after_deadline = rig.until_rest(20_000);

    let (r_end, c_end) = counts();
    ARMED.store(false, Ordering::SeqCst);

    states.push(format!(
        "goals accepted: {ok_a} {ok_b} {ok_b2} {ok_c} {ok_a2}"
    ));
    states.push(format!("preempted in segment {segment_at_preempt}"));
    states.push(format!("after brake: {after_brake:?}"));
    states.push(format!("after goal B: {after_b:?}"));
    states.push(format!("after contact: {after_contact:?}"));
    states.push(format!("after deadline: {after_deadline:?}"));
    for s in &states {
        println!("no_alloc: {s}");
    }
    if !(ok_a && ok_b && ok_b2 && ok_c && ok_a2) {
        failures.push("a goal was refused".to_string());
    }
    if segment_at_preempt != 1 {
        failures.push(format!(
            "preemption in segment {segment_at_preempt}, expected 1"
        ));
    }
    if after_brake != MotionState::Stopped(BrakeReason::Requested) {
        failures.push(format!("brake ended in {after_brake:?}"));
    }
    if after_b != MotionState::Done {
        failures.push(format!("goal B ended in {after_b:?}"));
    }
    if after_contact != MotionState::Stopped(BrakeReason::Contact) {
        failures.push(format!("contact ended in {after_contact:?}"));
    }
    if after_deadline != MotionState::Stopped(BrakeReason::DeadlineMissed) {
        failures.push(format!("deadline ended in {after_deadline:?}"));
    }
    let (rust, c) = (r_end - r_start, c_end - c_start);
    println!(
        "no_alloc: {} cycles with goals, preemption, brake, contact stop, deadline miss: \
         {rust} Rust allocations, {c} C/C++ allocations",
        rig.cycles
    );
    if rust != 0 || c != 0 {
        failures.push(format!(
            "{rust} Rust and {c} C/C++ allocations during cycles"
        ));
    }
    if failures.is_empty() {
        println!("test no_alloc ... ok");
        println!("1 passed, 0 failed");
    } else {
        for f in &failures {
            eprintln!("no_alloc: FAILED: {f}");
        }
        println!("0 passed, 1 failed");
        std::process::exit(1);
    }
}
