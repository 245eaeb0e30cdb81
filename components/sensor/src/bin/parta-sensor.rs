//! `parta-sensor`: `camera/depth` (+ `camera/labels`) in, `perception/cloud` out. See
//! [`parta_sensor::node`]; settings are [`parta_sensor::node::SensorSettings`].

fn main() -> std::process::ExitCode {
    parta_runtime::node_main(
        "sensor",
        |rt, settings: parta_sensor::node::SensorSettings| {
            parta_sensor::node::run(rt, &settings, None).map(|_| std::process::ExitCode::SUCCESS)
        },
    )
}
