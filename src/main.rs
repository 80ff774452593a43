use clap::Parser;
use excavator_dyn::cli::{self, Cli};

fn main() -> std::process::ExitCode {
    let cli = cli::run_fast_path(std::env::args_os()).unwrap_or_else(Cli::parse);
    cli::main_with(cli)
}
