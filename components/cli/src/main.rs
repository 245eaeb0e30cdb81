fn main() -> std::process::ExitCode {
    parta_cli::main()
}
