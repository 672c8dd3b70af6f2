//! `deepga table` and `deepga plot` over a tree of run folders.
use anyhow::Result;
use std::path::{Path, PathBuf};

/// Thesis Table 7.2 (text on stdout, CSV and Markdown files).
pub fn table(results: &Path, out: Option<PathBuf>, published: bool) -> Result<()> {
    let out = out.unwrap_or_else(|| results.join("report"));
    let t = deepga::report::table(results, &out, published)?;
    print!("{}", t.text);
    println!("wrote {} and {}", t.csv_path.display(), t.md_path.display());
    Ok(())
}

/// Thesis Figure 7.2, one PNG per game.
pub fn plot(results: &Path, out: Option<PathBuf>, seed: u64) -> Result<()> {
    let out = out.unwrap_or_else(|| results.join("report"));
    for p in deepga::report::plot(results, &out, seed)? {
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// `deepga status`: the table once, or with `watch` redrawn in place every `interval`
/// seconds until Ctrl-C (the screen is cleared with the ANSI sequence that `clear`
/// uses; the table is text, not a progress bar, so indicatif has nothing to add here).
pub fn status(results: &Path, watch: bool, interval: f64) -> Result<()> {
    if !(interval.is_finite() && interval >= 0.2) {
        anyhow::bail!("--interval {interval} must be at least 0.2 seconds");
    }
    loop {
        let text = deepga::report::status::render_text(&deepga::report::status::status(results)?);
        if !watch {
            print!("{text}");
            return Ok(());
        }
        print!(
            "\x1b[H\x1b[2J{}\n{}  (every {interval} s; Ctrl-C to stop)\n",
            text,
            results.display()
        );
        use std::io::Write;
        std::io::stdout().flush()?;
        std::thread::sleep(std::time::Duration::from_secs_f64(interval));
    }
}

/// `deepga report`: the HTML page.
pub fn html(results: &Path, out: Option<PathBuf>, published: bool) -> Result<()> {
    let out = out.unwrap_or_else(|| results.join("report"));
    let path = deepga::report::html::write_report(results, &out, published)?;
    println!("wrote {}", path.display());
    Ok(())
}
