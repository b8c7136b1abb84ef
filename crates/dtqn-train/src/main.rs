//! The `dtqn` command line.

/// mimalloc keeps freed memory for reuse: with the system allocator every large tensor of an
/// update is a fresh `mmap`, and page faults cost about 13 % of an update (see
/// docs/BENCHMARKS.md).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    dtqn_train::cli::main()
}
