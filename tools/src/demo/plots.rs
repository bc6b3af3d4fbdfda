//! Time-series and histogram figures of the demo report (joint positions against limits,
//! tracking error, loop jitter, compute time, IPC latency), drawn with plotters into PNG files.
//!
//! Text needs a TrueType font: the set-up installs Debian's DejaVu fonts; without one the figures
//! are still drawn, without labels, and the report says so.

use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a system font for plotters' "sans-serif" family once; returns whether one was found.
pub fn ensure_font() -> bool {
    static FOUND: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FOUND.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                // plotters keeps the font for the process lifetime.
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// One named line of a time-series plot.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// Dashed reference line (limits) instead of data.
    pub reference: bool,
}

fn bounds(series: &[Series]) -> (f64, f64, f64, f64) {
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() {
                b.0 = b.0.min(x);
                b.1 = b.1.max(x);
                b.2 = b.2.min(y);
                b.3 = b.3.max(y);
            }
        }
    }
    if !b.0.is_finite() {
        return (0.0, 1.0, 0.0, 1.0);
    }
    if b.1 - b.0 < 1e-12 {
        b.1 = b.0 + 1.0;
    }
    let pad = ((b.3 - b.2) * 0.05).max(1e-9);
    (b.0, b.1, b.2 - pad, b.3 + pad)
}

/// Draws `series` as lines into a `width x height` PNG.
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    size: (u32, u32),
) -> Result<()> {
    let labels = ensure_font();
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let (x0, x1, y0, y1) = bounds(series);
    let mut b = ChartBuilder::on(&root);
    b.margin(12).x_label_area_size(40).y_label_area_size(64);
    if labels {
        b.caption(title, ("sans-serif", 20));
    }
    let mut chart = b.build_cartesian_2d(x0..x1, y0..y1)?;
    let mut mesh = chart.configure_mesh();
    if labels {
        mesh.x_desc(x_label).y_desc(y_label);
    } else {
        mesh.disable_x_axis().disable_y_axis();
    }
    mesh.draw()?;
    for (i, s) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let style = ShapeStyle::from(color).stroke_width(if s.reference { 1 } else { 2 });
        let drawn = if s.reference {
            chart.draw_series(DashedLineSeries::new(s.points.iter().copied(), 6, 4, style))?
        } else {
            chart.draw_series(LineSeries::new(s.points.iter().copied(), style))?
        };
        if labels {
            drawn
                .label(s.name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
        }
    }
    if labels && series.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Draws a histogram of `samples` with `bins` equal bins, log-scaled counts so the tail shows.
pub fn histogram(
    path: &Path,
    title: &str,
    x_label: &str,
    samples: &[f64],
    bins: usize,
    size: (u32, u32),
) -> Result<()> {
    let labels = ensure_font();
    let v: Vec<f64> = samples.iter().copied().filter(|x| x.is_finite()).collect();
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let (lo, hi) = if v.is_empty() {
        (0.0, 1.0)
    } else if hi - lo < 1e-12 {
        (lo, lo + 1.0)
    } else {
        (lo, hi)
    };
    let bins = bins.max(1);
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0u64; bins];
    for &x in &v {
        let i = (((x - lo) / w) as usize).min(bins - 1);
        counts[i] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let mut b = ChartBuilder::on(&root);
    b.margin(12).x_label_area_size(40).y_label_area_size(64);
    if labels {
        b.caption(title, ("sans-serif", 20));
    }
    let mut chart = b.build_cartesian_2d(lo..hi, (0.5f64..top * 2.0).log_scale())?;
    let mut mesh = chart.configure_mesh();
    if labels {
        mesh.x_desc(x_label).y_desc("count");
    } else {
        mesh.disable_x_axis().disable_y_axis();
    }
    mesh.draw()?;
    chart.draw_series(
        counts
            .iter()
            .enumerate()
            .filter(|(_, &c)| c > 0)
            .map(|(i, &c)| {
                let x0 = lo + i as f64 * w;
                Rectangle::new([(x0, 0.5), (x0 + w, c as f64)], BLUE.mix(0.6).filled())
            }),
    )?;
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn is_png(p: &Path) -> bool {
        std::fs::read(p)
            .map(|b| b.starts_with(b"\x89PNG"))
            .unwrap_or(false)
    }

    #[test]
    fn line_plots_and_histograms_are_written_as_png_even_for_degenerate_data() {
        let d = tempfile::tempdir().unwrap();
        let s = vec![
            Series {
                name: "q".into(),
                points: (0..100)
                    .map(|i| (i as f64 * 0.01, (i as f64 * 0.1).sin()))
                    .collect(),
                reference: false,
            },
            Series {
                name: "limit".into(),
                points: vec![(0.0, 1.2), (1.0, 1.2)],
                reference: true,
            },
        ];
        let a = d.path().join("a.png");
        line_plot(&a, "t", "x", "y", &s, (400, 300)).unwrap();
        assert!(is_png(&a));
        let h = d.path().join("h.png");
        histogram(
            &h,
            "jitter",
            "us",
            &[1.0, 2.0, 2.0, 3.0, 50.0],
            20,
            (400, 300),
        )
        .unwrap();
        assert!(is_png(&h));
        let e = d.path().join("e.png");
        histogram(&e, "empty", "us", &[], 10, (400, 300)).unwrap();
        line_plot(&e, "empty", "x", "y", &[], (400, 300)).unwrap();
        assert!(is_png(&e));
    }
}
