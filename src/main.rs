use clap::Parser;

fn main() -> std::process::ExitCode {
    excavator_dyn::cli::main_with(excavator_dyn::cli::Cli::parse())
}
