fn main() -> anyhow::Result<()> {
    let _telemetry = parta_runtime::telemetry::init("sim");
    parta_sim::run_node()
}
