//! Proves that `Sensor::process` allocates nothing once its buffers are sized: the first frame
//! of a size sizes them, later frames of that size (with other content, labels or not) reuse
//! them. Its own test binary (`harness = false`): no harness threads allocate while it counts.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use parta_sensor::synthetic::{Camera, Scene};
use parta_sensor::{LabelImage, Sensor, SensorConfig};

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

struct Counting;

// SAFETY: forwards to `System`, only adds a counter.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn main() {
    let (w, h) = (320, 240);
    let near = Camera::looking_at([1.2, -0.6, 1.2], [0.0, 0.0, 0.45], w, h, 60.0);
    let far = Camera::looking_at([2.2, 0.8, 1.6], [0.0, 0.0, 0.45], w, h, 60.0);
    let scene = Scene::default()
        .with_floor(9)
        .with_box([-0.3, -0.4, 0.0], [0.3, 0.4, 0.9], 1)
        .with_box([0.3, -0.2, 0.0], [0.5, 0.2, 0.3], 2);
    let mut frames = Vec::new();
    for camera in [far, near] {
        let (mut depth, mut labels) = (Vec::new(), Vec::new());
        scene.render(&camera, &mut depth, &mut labels);
        frames.push((camera.header(0, 0), depth, labels));
    }
    let mut sensor = Sensor::new(SensorConfig::default()).expect("config");
    let mut cloud = Vec::new();
    // Sizes the buffers. The far view fills fewer voxels than the near one that follows.
    let (header, depth, _) = &frames[0];
    sensor
        .process(header, depth, None, &mut cloud)
        .expect("first frame");

    let before = ALLOCS.load(Ordering::Relaxed);
    let mut points = 0;
    for _ in 0..3 {
        for (header, depth, labels) in &frames {
            let labels = LabelImage {
                width: w,
                height: h,
                ids: labels,
            };
            points += sensor
                .process(header, depth, Some(labels), &mut cloud)
                .expect("frame")
                .points;
            points += sensor
                .process(header, depth, None, &mut cloud)
                .expect("frame")
                .points;
        }
    }
    let allocations = ALLOCS.load(Ordering::Relaxed) - before;
    assert_eq!(points, 12 * 2048);
    assert_eq!(
        allocations, 0,
        "Sensor::process allocated {allocations} times"
    );
    println!("no_alloc: 12 frames processed, 0 allocations");
}
