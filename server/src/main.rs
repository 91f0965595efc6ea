//! The `hydrotwin` binary.

fn main() -> std::process::ExitCode {
    hydrotwin::cli::run(std::env::args_os())
}
