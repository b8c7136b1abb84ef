//! The `dtqn` command line.

fn main() -> std::process::ExitCode {
    dtqn_train::cli::main()
}
