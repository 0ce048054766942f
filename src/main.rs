//! The `empower` binary: a thin layer of subcommands over the library.

mod cli;

use clap::Parser;

/// Weights messages are ~1 MB and arrive every few milliseconds. glibc
/// serves blocks that large with fresh mmaps (or trims them back to the
/// kernel when freed), so every message cost ~800 page faults (~1.5 ms a
/// policy update in a node process); keep such blocks on the heap instead.
fn keep_large_allocations() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator tunables; called before any
    // thread starts.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
    }
}

fn main() {
    keep_large_allocations();
    // Like other command-line tools: a closed stdout (`| head`) ends the
    // program quietly instead of a panic on the next print.
    #[cfg(unix)]
    // SAFETY: restores the default disposition of one signal at start-up.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = cli::Cli::parse();
    if let Err(e) = cli::run(args) {
        match e.downcast_ref::<cli::Exit>() {
            Some(x) => {
                if !x.message.is_empty() {
                    eprintln!("error: {}", x.message);
                }
                std::process::exit(x.code);
            }
            None => {
                eprintln!("error: {e:#}");
                std::process::exit(1);
            }
        }
    }
}
