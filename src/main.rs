//! The `bindsim` command line: a thin shell over the `sim` and `sensors` crates. `main`
//! parses flags and calls one `run` per subcommand; every error becomes one line on stderr
//! and exit code 2.

mod cli;
mod commands;
#[cfg(feature = "rerun")]
mod recording;

use clap::Parser;
use std::process::ExitCode;

/// Keeps freed heap memory in the process. glibc's malloc hands blocks above its mmap
/// threshold (128 KiB, adaptive up to 32 MiB) back to the kernel on free and trims the heap
/// top beyond 128 KiB; training allocates and frees tensors of that size in every operation,
/// so each one faulted in fresh zeroed pages: a fifth of a training step's time went to the
/// kernel (docs/training-profile.md). With the largest threshold glibc accepts (32 MiB,
/// `DEFAULT_MMAP_THRESHOLD_MAX` on 64-bit) and no trimming, freed blocks are reused.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn keep_freed_memory() {
    // SAFETY: `mallopt` only changes malloc's tuning parameters; it is called before any
    // other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}

/// Ends quietly when stdout's reader goes away (`bindsim faults list | head`), as Unix tools
/// do: Rust ignores SIGPIPE, so the next print would fail and report an internal error.
#[cfg(unix)]
#[allow(unsafe_code)]
fn quiet_broken_pipe() {
    // SAFETY: restores the default disposition of one signal before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn quiet_broken_pipe() {}

fn main() -> ExitCode {
    keep_freed_memory();
    quiet_broken_pipe();
    std::panic::set_hook(Box::new(|info| {
        let at = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        eprintln!(
            "error: internal error{at}: {} (please report this)",
            msg.replace('\n', " ")
        );
    }));
    let cli = match cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help and --version.
            print!("{e}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            // One line: clap's first line (with the list it introduces, as for missing
            // arguments), pointing at --help for the rest.
            let rendered = e.to_string();
            let mut lines = rendered.lines().skip_while(|l| l.trim().is_empty());
            let mut first = lines
                .next()
                .unwrap_or("error: bad arguments")
                .trim_end()
                .to_string();
            if first.ends_with(':') {
                let listed: Vec<&str> = lines
                    .take_while(|l| !l.trim().is_empty())
                    .map(str::trim)
                    .collect();
                first = format!("{first} {}", listed.join(", "));
            }
            eprintln!("{first} (see --help)");
            return ExitCode::from(2);
        }
    };
    match commands::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", cli::worded(&e).replace('\n', " "));
            ExitCode::from(2)
        }
    }
}
