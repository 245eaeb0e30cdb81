//! `parta-segmenter`: `perception/cloud` in, `perception/parts` out. See
//! [`parta_segmenter::node`]; settings are [`parta_segmenter::node::SegmenterSettings`].

fn main() -> anyhow::Result<()> {
    let _telemetry = parta_runtime::telemetry::init("segmenter");
    let rt = parta_runtime::Runtime::builder("segmenter").create()?;
    let settings: parta_segmenter::node::SegmenterSettings = rt.settings()?;
    let report = parta_segmenter::node::run(&rt, &settings, None)?;
    parta_runtime::telemetry::write_report(&report)?;
    Ok(())
}
