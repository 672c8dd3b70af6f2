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
