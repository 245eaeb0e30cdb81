//! `parta-sensor`: `camera/depth` (+ `camera/labels`) in, `perception/cloud` out. See
//! [`parta_sensor::node`]; settings are [`parta_sensor::node::SensorSettings`].

// Counted, so the node can say what it holds live (`parta_runtime::heap`).
#[global_allocator]
static ALLOCATOR: parta_runtime::heap::Counting<std::alloc::System> =
    parta_runtime::heap::Counting::new(std::alloc::System);

fn main() -> std::process::ExitCode {
    parta_runtime::node_main(
        "sensor",
        |rt, settings: parta_sensor::node::SensorSettings| {
            parta_sensor::node::run(rt, &settings, None).map(|_| std::process::ExitCode::SUCCESS)
        },
    )
}
