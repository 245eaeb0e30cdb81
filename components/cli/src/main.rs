// Counted, so the summary lines say what the node holds live (`parta_runtime::heap`).
#[global_allocator]
static ALLOCATOR: parta_runtime::heap::Counting<mimalloc::MiMalloc> =
    parta_runtime::heap::Counting::new(mimalloc::MiMalloc);

fn main() -> std::process::ExitCode {
    parta_cli::main()
}
