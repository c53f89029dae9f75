//! The `corral` binary. See `lib.rs` for the layout.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "corral", version, about = "Online first-person herding experiments: server, simulator, tools")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run trials headless with artificial herders in every slot; JSON lines on stdout.
    Simulate(corral_server::simulate::SimulateArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => corral_server::simulate::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
