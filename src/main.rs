//! The `deepga` command line. Library code returns typed errors; this binary is the
//! only place that uses `anyhow`, and `main` prints an error's chain once, on one line.
use std::process::ExitCode;

mod cli;

fn main() -> ExitCode {
    match cli::run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", cli::one_line(&e));
            ExitCode::FAILURE
        }
    }
}
