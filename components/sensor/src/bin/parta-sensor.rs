//! `parta-sensor`: `camera/depth` (+ `camera/labels`) in, `perception/cloud` out. See
//! [`parta_sensor::node`]; settings are [`parta_sensor::node::SensorSettings`].

fn main() -> anyhow::Result<()> {
    let _telemetry = parta_runtime::telemetry::init("sensor");
    let rt = parta_runtime::Runtime::builder("sensor").create()?;
    let settings: parta_sensor::node::SensorSettings = rt.settings()?;
    parta_sensor::node::run(&rt, &settings, None)?;
    Ok(())
}
