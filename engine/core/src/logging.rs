//! Logging (tracing) for the installation: `-v`/`-q` or `RUST_LOG`, plus system timing.

use crate::diagnostics::SystemTimingLayer;
use tracing_subscriber::prelude::*;
use tracing_subscriber::{EnvFilter, fmt};

/// `verbosity`: 0 = info, 1 = debug, 2+ = trace, −1 = warnings, −2 = errors only.
/// `RUST_LOG` overrides it. Call once per process.
pub fn init(verbosity: i8) {
    let level = match verbosity {
        i8::MIN..=-2 => "error",
        -1 => "warn",
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        // wgpu and naga are chatty at info; keep them at warn unless asked.
        EnvFilter::new(format!("{level},wgpu_core=warn,wgpu_hal=warn,naga=warn"))
    });
    // The timing layer is unfiltered: the log level must not switch system timing off.
    let _ = tracing_subscriber::registry()
        .with(
            fmt::layer()
                .with_writer(std::io::stderr)
                .with_target(false)
                .with_filter(filter),
        )
        .with(SystemTimingLayer)
        .try_init();
}
