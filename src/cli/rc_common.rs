//! Helpers shared by the RC Task's commands, [`super::rc`] (chapters 3, 5, 6) and
//! [`super::rc_neat`] (chapter 4): both use this module and neither uses the other's
//! helpers, so the two files form no import circle.
use deepga::rc::robustness::RobustnessReport;
use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar `what [bar] pos/len [elapsed] msg`.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    let style = ProgressStyle::with_template(&format!(
        "{what} {{bar:30}} {{pos}}/{{len}} [{{elapsed_precise}}] {{msg}}"
    ))
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    pb.set_style(style);
    pb
}

/// Prints a Robustness-Test report on one line.
pub fn print_robustness(r: &RobustnessReport, seconds: f64) {
    println!(
        "robustness: {}/{} completed ({:.2} %), mean age {:.2}, deaths trap {} water {} age {} stuck {} ({:.2} s)",
        r.completed,
        r.worlds,
        r.completion * 100.0,
        r.mean_age,
        r.deaths.trap,
        r.deaths.water,
        r.deaths.age,
        r.deaths.stuck,
        seconds
    );
}
