//! `sim-server`: parses the command line and hands it to [`cli::run`].

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = cli::Cli::parse();
    let result = mate_cli::interrupt::install()
        .map_err(anyhow::Error::msg)
        .and_then(|()| cli::run(cli));
    // A command stopped by a signal says what it kept and ends with that signal's status.
    let interrupted =
        mate_cli::interrupt::exit_status().map(|s| std::process::ExitCode::from(s as u8));
    match result {
        Ok(()) => interrupted.unwrap_or(std::process::ExitCode::SUCCESS),
        Err(e) => {
            // One line: the library errors already name the file, the field and the fix.
            eprintln!("sim-server: {e:#}");
            interrupted.unwrap_or(std::process::ExitCode::FAILURE)
        }
    }
}
