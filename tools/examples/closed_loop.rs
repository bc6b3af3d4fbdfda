//! The closed-loop figure of the planner issue: `rodyman stretch` (planner and SPH plant) from the
//! default ball to each of the planner's 23 evaluation targets
//! ([`planner::target::evaluation_targets`]), two runs at a time, and a table of where each
//! ended. The open-loop counterpart is `planner/examples/fewest_actions.rs`.
//!
//! `closed_loop [--out DIR] [--jobs N] [--targets T1,T2,...] [STRETCH OPTION]...`: every other
//! option goes to each `stretch` run as given (`--lut`, `--search greedy`, `--config`,
//! `--max-actions`, `--plant-particle-radius`, ...). Each run's figures and summary.json go to
//! DIR/<target>; DIR/closed_loop.md and DIR/closed_loop.json hold the table, DIR/closed_loop.png
//! every run's end shape over its target (green reached, red not). About 4.5 min for
//! the 23 targets on 2 cores with the shipped table. Exits 1 when a run failed (its row says
//! why), 2 on bad options.

use std::path::PathBuf;

use tools::cmd::stretch::{batch_markdown, run_batch, BatchRow};

const USAGE: &str = "\
usage: closed_loop [--out DIR] [--jobs N] [--targets T1,T2,...] [STRETCH OPTION]...
  --out      where each run and the table go (default out/closed_loop)
  --jobs     runs at a time (2)
  --targets  comma-separated targets (default: the 23 evaluation targets)
Every other option goes to each `rodyman stretch` run (--lut, --search greedy, --config, ...).";

fn fail(what: &str) -> ! {
    eprintln!("closed_loop: {what}");
    std::process::exit(2)
}

fn main() {
    let mut out = PathBuf::from("out/closed_loop");
    let mut jobs = 2usize;
    let mut targets = planner::target::evaluation_targets();
    let mut common = Vec::new();
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = |name: &str| {
            it.next()
                .unwrap_or_else(|| fail(&format!("{name} needs a value")))
        };
        match a.as_str() {
            "--out" => out = PathBuf::from(value("--out")),
            "--jobs" => {
                jobs = value("--jobs")
                    .parse()
                    .ok()
                    .filter(|&j| j >= 1)
                    .unwrap_or_else(|| fail("--jobs needs a whole number >= 1"))
            }
            "--targets" => targets = value("--targets").split(',').map(str::to_string).collect(),
            "--target" => fail("--target is per run here: use --targets T1,T2,..."),
            "--help" | "-h" => {
                println!("{USAGE}");
                return;
            }
            _ => common.push(a),
        }
    }
    if let Err(e) = std::fs::create_dir_all(&out) {
        fail(&format!("{}: {e}", out.display()));
    }
    let t0 = std::time::Instant::now();
    let rows = run_batch(&targets, &common, &out, jobs, &|r: &BatchRow, k, n| {
        eprintln!(
            "closed_loop: [{k}/{n}] {}: {} after {} actions{} ({:.0} s, {:.0} s elapsed)",
            r.target,
            r.final_cost
                .map_or("no result".into(), |c| format!("cost {c:.3}")),
            r.actions,
            if r.reached { ", reached" } else { "" },
            r.seconds,
            t0.elapsed().as_secs_f64()
        );
    });
    // The options head the table: runs with and without `--search greedy` share the default
    // --out, and a table that does not say which search made it cannot be told from the other.
    let options = if common.is_empty() {
        "none (the defaults)".to_string()
    } else {
        format!("`{}`", common.join(" "))
    };
    let md = format!(
        "`rodyman stretch` options: {options}\n\n{}",
        batch_markdown(&rows)
    );
    print!("{md}");
    let json = serde_json::json!({
        "stretch_options": common,
        "rows": rows,
        "reached": rows.iter().filter(|r| r.reached).count(),
        "targets": rows.len(),
        "wall_seconds": t0.elapsed().as_secs_f64(),
    });
    let write = |name: &str, text: String| {
        let p = out.join(name);
        if let Err(e) = std::fs::write(&p, text) {
            fail(&format!("{}: {e}", p.display()));
        }
    };
    write("closed_loop.md", md.clone());
    let png = out.join("closed_loop.png");
    if let Err(e) = tools::cmd::stretch::batch_figure(&png, &rows) {
        fail(&format!("{}: {e:#}", png.display()));
    }
    write(
        "closed_loop.json",
        serde_json::to_string_pretty(&json).unwrap_or_default(),
    );
    eprintln!(
        "closed_loop: table in {}",
        out.join("closed_loop.md").display()
    );
    if rows.iter().any(|r| r.error.is_some()) {
        std::process::exit(1);
    }
}
