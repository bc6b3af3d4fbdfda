//! The demo's report: `summary.json` with the figures a paper table needs, and `report.html`
//! that shows every figure with a caption. Plain HTML with relative image links, so the directory
//! can be copied, archived or opened from a file browser.

use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;

/// `DIR/summary.json` of a demo run (issue 7 contract).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DemoSummary {
    /// Cost (eq. 9.6, saturated) of the last observation against the target.
    pub final_cost: f64,
    /// IoU of the last observation with the target.
    pub iou: f64,
    /// Rolling actions executed.
    pub actions: u32,
    /// Times the planner replanned because the observation left the prediction's bounds.
    pub replans: u32,
    /// Deadlines rt_control missed (overruns) over the run.
    pub missed_deadlines: u64,
    /// Milliseconds the hypervisor took from the CPU reserved for the 1 kHz loop (`/proc/stat`
    /// steal; null when no CPU was reserved or the kernel does not tell): on a virtual machine
    /// most missed deadlines are this, and the check allows one per stolen millisecond.
    pub rt_cpu_steal_ms: Option<f64>,
    /// Longest cycle of the loop (wake-up to the end of publishing), microseconds: the loop's
    /// own work, or a stall inside a cycle.
    pub longest_cycle_us: f64,
    /// Latest wake-up of the loop after its scheduled start, microseconds: the kernel or host.
    pub latest_wakeup_us: f64,
    /// Largest pin position tracking error while tracking, metres.
    pub max_tracking_error_m: f64,
    /// Wall time of the run, seconds.
    pub duration_s: f64,
    /// Target specification as given.
    pub target: String,
    /// How CAN was carried: "vcan" or the shared-memory stand-in.
    pub can: String,
    /// Whether the target was reached (cost <= the saturation threshold).
    pub reached: bool,
    /// How the run ended, as the demo's last line says it (e.g. "target reached",
    /// "rt_control fault Overrun").
    pub outcome: String,
}

/// One figure of the report.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Section title.
    pub title: String,
    /// File name relative to the report directory.
    pub file: String,
    /// What the reader should look at.
    pub caption: String,
}

/// Writes `summary.json` and `report.html` into `dir`.
pub fn write_report(
    dir: &Path,
    summary: &DemoSummary,
    figures: &[Figure],
    notes: &[String],
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let json = serde_json::to_string_pretty(summary)?;
    std::fs::write(dir.join("summary.json"), json + "\n")?;
    let mut html = String::new();
    html.push_str(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>RoDyMan demo report</title>\n",
    );
    html.push_str("<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}\
        table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:4px 10px;text-align:left}\
        figure{margin:2em 0}img{max-width:100%;border:1px solid #ddd}figcaption{color:#555}</style></head><body>\n");
    html.push_str("<h1>RoDyMan dough stretching &mdash; simulation run</h1>\n<table>\n");
    let rows: [(&str, String); 12] = [
        ("target", escape(&summary.target)),
        ("reached", summary.reached.to_string()),
        ("final cost (eq. 9.6)", format!("{:.3}", summary.final_cost)),
        ("IoU with target", format!("{:.3}", summary.iou)),
        ("actions", summary.actions.to_string()),
        ("replans", summary.replans.to_string()),
        (
            "missed deadlines (1 kHz loop)",
            summary.missed_deadlines.to_string(),
        ),
        (
            "host steal on the loop's CPU",
            super::steal::fmt_ms(summary.rt_cpu_steal_ms),
        ),
        (
            "longest cycle / latest wake-up",
            format!(
                "{:.0} us / {:.0} us",
                summary.longest_cycle_us, summary.latest_wakeup_us
            ),
        ),
        (
            "max pin tracking error",
            format!("{:.3} mm", summary.max_tracking_error_m * 1e3),
        ),
        ("duration", format!("{:.1} s", summary.duration_s)),
        ("CAN", escape(&summary.can)),
    ];
    for (k, v) in rows {
        html.push_str(&format!("<tr><th>{k}</th><td>{v}</td></tr>\n"));
    }
    html.push_str("</table>\n");
    if !notes.is_empty() {
        html.push_str("<h2>Notes</h2><ul>\n");
        for n in notes {
            html.push_str(&format!("<li>{}</li>\n", escape(n)));
        }
        html.push_str("</ul>\n");
    }
    for f in figures {
        html.push_str(&format!(
            "<figure><h2>{}</h2><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>\n",
            escape(&f.title),
            escape(&f.file),
            escape(&f.title),
            escape(&f.caption)
        ));
    }
    html.push_str("<p><a href=\"summary.json\">summary.json</a> &middot; logs of every process in <code>logs/</code></p>\n</body></html>\n");
    std::fs::write(dir.join("report.html"), html)?;
    Ok(())
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_holds_the_summary_fields_and_links_every_figure() {
        let d = tempfile::tempdir().unwrap();
        let s = DemoSummary {
            final_cost: 0.08,
            iou: 0.81,
            actions: 5,
            replans: 1,
            missed_deadlines: 0,
            rt_cpu_steal_ms: Some(12.0),
            longest_cycle_us: 212.4,
            latest_wakeup_us: 850.0,
            max_tracking_error_m: 0.0004,
            duration_s: 120.0,
            target: "circle:0.18".into(),
            can: "shm stand-in".into(),
            reached: true,
            outcome: "target reached".into(),
        };
        let figs = vec![Figure {
            title: "Shapes <after> actions".into(),
            file: "shapes.png".into(),
            caption: "red: dough".into(),
        }];
        write_report(d.path(), &s, &figs, &["note & more".into()]).unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.path().join("summary.json")).unwrap())
                .unwrap();
        for k in [
            "final_cost",
            "iou",
            "actions",
            "replans",
            "missed_deadlines",
            "max_tracking_error_m",
            "duration_s",
        ] {
            assert!(v.get(k).is_some(), "summary lacks {k}");
        }
        assert_eq!(v["actions"], 5);
        assert_eq!(v["outcome"], "target reached");
        assert_eq!(v["rt_cpu_steal_ms"], 12.0);
        let html = std::fs::read_to_string(d.path().join("report.html")).unwrap();
        assert!(html.contains("src=\"shapes.png\""));
        assert!(html.contains("Shapes &lt;after&gt; actions"));
        assert!(html.contains("note &amp; more"));
        assert!(html.contains("<td>12 ms</td>"), "{html}");
        assert_eq!(v["longest_cycle_us"], 212.4);
        assert!(html.contains("<td>212 us / 850 us</td>"), "{html}");
    }
}
