//! Stage 6b: the HTTP transport (axum). PLACEHOLDER — issue 4.

/// `excavator-dyn serve` options (flags and environment variables).
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "EXCAVATOR_DYN_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: String,
}

/// Serve until SIGTERM/SIGINT. Blocks the calling thread.
pub fn serve(args: ServeArgs) -> Result<(), String> {
    let _ = args;
    Err("not yet".into())
}
