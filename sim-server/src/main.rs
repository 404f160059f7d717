//! `sim-server`: parses the command line and hands it to [`cli::run`].

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    match cli::run(cli::Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // One line: the library errors already name the file, the field and the fix.
            eprintln!("sim-server: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
