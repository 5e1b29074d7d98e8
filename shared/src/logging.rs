//! [`init_stderr_logging`]: the `tracing` subscriber both binaries install.

/// Installs a `tracing` subscriber that writes to stderr, filtered by `RUST_LOG` (for example
/// `RUST_LOG=debug`, or `RUST_LOG=rt_controller=debug`); `info` and above when it is unset or
/// cannot be parsed. Call once, at the start of `main`.
pub fn init_stderr_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
}
