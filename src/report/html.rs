//! `deepga report RESULTS`: one self-contained HTML page, `report/index.html`, that
//! opens from disk with no server and no network (no script, no external style, font
//! or image: the charts and GIFs are embedded as `data:` URIs, so the one file can be
//! sent to a colleague). It holds Table 7.2 (the cells of `deepga table`, with the
//! human-normalised `hns` columns, and the published sources' columns when asked, each
//! named under the table), the across-seeds tables (with the human-normalised aggregates) of `deepga table` (default bootstrap
//! settings), Figure 7.2 per game and network (the charts of `deepga plot`,
//! bootstrap seed 1 as `study` uses), the per-run table of `deepga status`, and each
//! run's elite GIF where one was made (`*.gif` files in the run folder, e.g. from
//! `deepga play --elite RUN/elite.json --gif RUN/elite.gif`).
use super::plot::{build_charts, chart_file_name, chart_png, CurveOptions};
use super::published::Sources;
use super::runs::display_game;
use super::seeds::{self, across_seeds, SeedOptions};
use super::status::{bar, budget_text, elite_text, fmt_duration, state_text, status, RunState};
use super::table::{build_rows, display_table, legend};
use super::{write_new, ReportError};
use base64::Engine;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The report's file name.
pub const REPORT_HTML: &str = "index.html";
/// The bootstrap seed of the embedded charts (the one `study` plots with).
pub const CHART_SEED: u64 = 1;

/// Escapes text for HTML. Written here: five replacements, not worth a dependency.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&#39;")
}

fn data_uri(mime: &str, bytes: &[u8]) -> String {
    format!(
        "data:{mime};base64,{}",
        base64::engine::general_purpose::STANDARD.encode(bytes)
    )
}

const STYLE: &str = "body{font-family:sans-serif;margin:2em;color:#222;background:#fff}
h1{font-size:1.6em}h2{margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;font-size:0.9em}th,td{border:1px solid #bbb;padding:3px 7px}
th{background:#eef}td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.finished td.state{color:#176117}tr.running td.state{color:#1a4fa0}
tr.stalled td.state{color:#a06a00;font-weight:bold}tr.failed td.state{color:#b00;font-weight:bold}
.bar{font-family:monospace}figure{display:inline-block;margin:0.5em}
figcaption{font-size:0.85em;text-align:center}img.chart{max-width:100%}";

/// Whether a cell is shown right-aligned (numbers, p-values, `-`).
fn numeric(cell: &str) -> bool {
    let c = cell.trim_start_matches(['<', ' ', '+', '-']);
    cell == "-" || c.chars().next().is_some_and(|ch| ch.is_ascii_digit())
}

/// The GIFs in a run folder, by name.
fn gifs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "gif"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// A `<table id="{id}">` of text cells, numbers right-aligned.
fn html_table(h: &mut String, id: &str, header: &[String], body: &[Vec<String>]) {
    let _ = write!(h, "<table id=\"{id}\"><thead><tr>");
    for c in header {
        let _ = write!(h, "<th>{}</th>", esc(c));
    }
    h.push_str("</tr></thead><tbody>\n");
    for r in body {
        h.push_str("<tr>");
        for c in r {
            let class = if numeric(c) { " class=\"num\"" } else { "" };
            let _ = write!(h, "<td{class}>{}</td>", esc(c));
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</tbody></table>\n");
}

/// The page's HTML for the results tree `root`; the across-seeds table's bootstrap
/// as `seeds` says (as `deepga table --reps --seed`).
pub fn render(
    root: &Path,
    published: impl Into<Sources>,
    seeds: &SeedOptions,
    baseline: Option<&str>,
) -> Result<String, ReportError> {
    let published: Sources = published.into();
    let runs = super::runs::load_runs_with(root, baseline)?;
    if runs.is_empty() {
        return Err(ReportError::NoRuns(root.to_path_buf()));
    }
    let rows = build_rows(&runs, published)?;
    let (header, body) = display_table(&rows, published);
    let charts = build_charts(&runs, &CurveOptions::default(), CHART_SEED)?;
    let st = status(root)?;
    let mut h = String::new();
    let title = format!("deepga report: {}", root.display());
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style></head><body>\n<h1>{}</h1>\n",
        esc(&title),
        esc(&title)
    );
    let _ = writeln!(
        h,
        "<p>{} runs: {} finished, {} running, {} stalled, {} failed. Written {} (UTC).</p>",
        st.runs.len(),
        st.count(RunState::Finished),
        st.count(RunState::Running),
        st.count(RunState::Stalled),
        st.count(RunState::Failed),
        crate::output::timestamp()
    );

    h.push_str("<h2 id=\"table\">Table 7.2: every variant against the standard network</h2>\n");
    h.push_str("<p>The thesis' test: best of 5 elites, 30 episodes each. Mean of the final elites' evaluations (the best run per side), the difference in percent, Welch's and Mann-Whitney's p (two-sided) over that elite's episodes; the cells of <code>deepga table</code>.</p>\n");
    html_table(&mut h, "table72", &header, &body);
    for line in legend(published).lines() {
        let _ = writeln!(h, "<p class=\"legend\">{}.</p>", esc(line));
    }

    let across = across_seeds(&runs, seeds)?;
    h.push_str("<h2 id=\"seeds\">Across seeds: every run one sample</h2>\n");
    let _ = writeln!(h, "<p>{}.</p>", esc(&seeds::caption(&across)));
    let (sh, sb) = seeds::display_rows(&across);
    html_table(&mut h, "across-seeds", &sh, &sb);
    let _ = writeln!(h, "<p>{}.</p>", esc(seeds::aggregate_caption()));
    let (ah, ab) = seeds::display_aggregates(&across);
    html_table(&mut h, "across-seeds-aggregate", &ah, &ab);
    let (hh, hb) = seeds::display_human_normalised(&across);
    if !hb.is_empty() {
        let _ = writeln!(h, "<p>{}.</p>", esc(seeds::human_normalised_caption()));
        html_table(&mut h, "across-seeds-hns", &hh, &hb);
    }

    h.push_str("<h2 id=\"curves\">Figure 7.2: median elite score over runs against frames</h2>\n");
    for c in &charts {
        let name = chart_file_name(&c.game, &c.arch);
        let png = chart_png(c, Path::new(&name), &CurveOptions::default())?;
        let _ = writeln!(
            h,
            "<figure><img class=\"chart\" alt=\"{}\" src=\"{}\"><figcaption>{} ({} network)</figcaption></figure>",
            esc(&name),
            data_uri("image/png", &png),
            esc(&display_game(&c.game)),
            esc(&c.arch)
        );
    }

    h.push_str("<h2 id=\"runs\">Runs (<code>deepga status</code>)</h2>\n<table id=\"runs-table\"><thead><tr>");
    for c in [
        "game",
        "variant",
        "seed",
        "gen",
        "frames / budget",
        "progress",
        "elite",
        "frames/s",
        "eta",
        "state",
        "folder",
    ] {
        let _ = write!(h, "<th>{c}</th>");
    }
    h.push_str("</tr></thead><tbody>\n");
    for r in &st.runs {
        let state = state_text(r);
        let cells = [
            (r.game.clone(), false),
            (r.variant.clone(), false),
            (r.seed.to_string(), true),
            (r.generations.to_string(), true),
            (budget_text(r), true),
            (bar(r.progress(), 20), false),
            (elite_text(r), true),
            (
                r.frames_per_second
                    .map(|f| format!("{f:.0}"))
                    .unwrap_or_else(|| "-".into()),
                true,
            ),
            (fmt_duration(r.eta_seconds), true),
            (state, false),
            (
                r.dir
                    .strip_prefix(root)
                    .unwrap_or(&r.dir)
                    .display()
                    .to_string(),
                false,
            ),
        ];
        let _ = write!(h, "<tr class=\"{}\">", r.state.label());
        for (i, (c, num)) in cells.iter().enumerate() {
            let class = match (i, num) {
                (5, _) => " class=\"bar\"",
                (9, _) => " class=\"state\"",
                (_, true) => " class=\"num\"",
                _ => "",
            };
            let _ = write!(h, "<td{class}>{}</td>", esc(c));
        }
        h.push_str("</tr>\n");
    }
    let _ = writeln!(
        h,
        "</tbody></table>\n<p>Frames {} of {}; ETA for the rest {}.</p>",
        st.frames_done,
        st.frames_total,
        fmt_duration(st.eta_seconds)
    );

    let with_gifs: Vec<_> = runs.iter().map(|r| (r, gifs(&r.dir))).collect();
    if with_gifs.iter().any(|(_, g)| !g.is_empty()) {
        h.push_str("<h2 id=\"gifs\">Elites playing</h2>\n");
        for (r, gs) in &with_gifs {
            for g in gs {
                let bytes = std::fs::read(g).map_err(|source| ReportError::Io {
                    path: g.clone(),
                    source,
                })?;
                let _ = writeln!(
                    h,
                    "<figure><img alt=\"{}\" src=\"{}\"><figcaption>{} {} seed {}: {}</figcaption></figure>",
                    esc(&g.display().to_string()),
                    data_uri("image/gif", &bytes),
                    esc(&display_game(&r.game)),
                    esc(&r.variant),
                    r.seed,
                    esc(&g.file_name().unwrap_or_default().to_string_lossy())
                );
            }
        }
    }
    h.push_str("</body></html>\n");
    Ok(h)
}

/// Writes [`render`]'s page to `out_dir/index.html` (the folder created if missing);
/// an existing page is never overwritten ([`ReportError::OutputExists`]).
pub fn write_report(
    root: &Path,
    out_dir: &Path,
    published: impl Into<Sources>,
    seeds: &SeedOptions,
    baseline: Option<&str>,
) -> Result<PathBuf, ReportError> {
    let path = out_dir.join(REPORT_HTML);
    super::refuse_existing(&[&path])?;
    let page = render(root, published, seeds, baseline)?;
    std::fs::create_dir_all(out_dir).map_err(|source| ReportError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    write_new(&path, page.as_bytes())?;
    Ok(path)
}
