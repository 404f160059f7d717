//! SIGINT and SIGTERM, handled alike by every long-running command: the first asks the command
//! to stop (it finishes or discards the unit of work in flight, keeps what finished and says
//! so); a second exits at once with the shell's status for that signal (130 or 143).

use std::sync::OnceLock;
use std::sync::atomic::{AtomicI32, Ordering};
use std::time::Duration;

/// The first signal received, 0 for none.
static RECEIVED: AtomicI32 = AtomicI32::new(0);
static INSTALLED: OnceLock<Result<(), String>> = OnceLock::new();

/// Starts listening for SIGINT and SIGTERM (once per process; later calls are no-ops).
pub fn install() -> Result<(), String> {
    INSTALLED.get_or_init(listen).clone()
}

#[cfg(unix)]
fn listen() -> Result<(), String> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
        .map_err(|e| format!("installing the SIGINT/SIGTERM handler: {e}"))?;
    std::thread::spawn(move || {
        for sig in signals.forever() {
            if RECEIVED
                .compare_exchange(0, sig, Ordering::AcqRel, Ordering::Acquire)
                .is_err()
            {
                eprintln!("{}: second signal, exiting now", program());
                std::process::exit(128 + sig);
            }
            eprintln!(
                "{}: {}, stopping; a second signal exits at once",
                program(),
                name(sig)
            );
        }
    });
    Ok(())
}

#[cfg(not(unix))]
fn listen() -> Result<(), String> {
    Ok(())
}

#[cfg(unix)]
fn name(sig: i32) -> &'static str {
    match sig {
        signal_hook::consts::SIGINT => "SIGINT",
        _ => "SIGTERM",
    }
}

/// This process's name, for its messages.
#[cfg(unix)]
fn program() -> String {
    std::env::args()
        .next()
        .and_then(|a| {
            std::path::Path::new(&a)
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
        })
        .unwrap_or_default()
}

/// Whether a stop was asked for.
pub fn requested() -> bool {
    RECEIVED.load(Ordering::Acquire) != 0
}

/// The exit status a command that stopped on a signal ends with (130 for SIGINT, 143 for
/// SIGTERM), once one was received.
pub fn exit_status() -> Option<i32> {
    match RECEIVED.load(Ordering::Acquire) {
        0 => None,
        sig => Some(128 + sig),
    }
}

/// Resolves once a stop was asked for (polled every 20 ms: a signal handler cannot wake a
/// future safely, and the latency is far below the second or two a command has).
pub async fn wait() {
    while !requested() {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
