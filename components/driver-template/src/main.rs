//! `parta-driver-template`: the template driver as a node. See [`parta_driver_template`];
//! settings are [`parta_driver_template::TemplateSettings`].

fn main() -> std::process::ExitCode {
    parta_runtime::node_main("driver-template", |rt, settings| {
        parta_driver_template::run(rt, &settings).map(|_| std::process::ExitCode::SUCCESS)
    })
}
