//! Planner figures (PNG, plotters), reused by `rodyman stretch` and the demo report:
//! the dough shape over its target (Fig. 9.17), the score table of a decision (Fig. 9.16), cost
//! and IoU per action, and the paths of the rolling pin's holding points (Fig. 9.9).
//!
//! Labels need a TrueType font (`crate::demo::plots::ensure_font`); without one the figures are
//! drawn without text.

use std::path::Path;

use anyhow::{Context, Result};
use hw_config::dough::DoughShape;
use ipc_schema::PathPhase;
use planner::pinpath::PinPath;
use planner::search::ScoreTable;
use plotters::prelude::*;

fn font_ok() -> bool {
    crate::demo::plots::ensure_font()
}

fn outline(s: &DoughShape) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = s.boundary().into_iter().map(|p| (p[0], p[1])).collect();
    if let Some(&f) = v.first() {
        v.push(f);
    }
    v
}

/// Draws `shape` (red, with its first ray as a red line) over `target` (black) on the plate
/// `[-w/2, w/2] x [-h/2, h/2]` (Fig. 9.17).
pub fn shape_over_target(
    path: &Path,
    shape: &DoughShape,
    target: &DoughShape,
    plate: [f64; 2],
    title: &str,
) -> Result<()> {
    let text = font_ok();
    let (w, h) = (0.5 * plate[0], 0.5 * plate[1]);
    let root = BitMapBackend::new(path, (640, 520)).into_drawing_area();
    root.fill(&WHITE).context("figure")?;
    let mut b = ChartBuilder::on(&root);
    b.margin(12);
    if text {
        b.caption(title, ("sans-serif", 18))
            .x_label_area_size(30)
            .y_label_area_size(45);
    }
    let mut chart = b
        .build_cartesian_2d(-w..w, -h..h)
        .map_err(|e| anyhow::anyhow!("figure {}: {e}", path.display()))?;
    if text {
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .draw()
            .map_err(|e| anyhow::anyhow!("figure: {e}"))?;
    }
    let err = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("figure {}: {e:?}", path.display());
    chart
        .draw_series(std::iter::once(Polygon::new(
            outline(shape),
            RGBColor(255, 190, 190).filled(),
        )))
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(outline(target), BLACK.stroke_width(2)))
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(outline(shape), RED.stroke_width(2)))
        .map_err(err)?;
    let tip = shape.ray_tip(0);
    chart
        .draw_series(LineSeries::new(
            vec![(shape.center[0], shape.center[1]), (tip[0], tip[1])],
            RED.stroke_width(1),
        ))
        .map_err(err)?;
    root.present()
        .map_err(|e| anyhow::anyhow!("figure {}: {e}", path.display()))?;
    Ok(())
}

/// One panel of [`shapes_grid`]: where a run ended over its target.
#[derive(Debug)]
pub struct GridCell<'a> {
    /// The dough at the end (`None`: the run took no action or wrote no summary).
    pub shape: Option<&'a DoughShape>,
    /// The target (`None`: the target did not parse).
    pub target: Option<&'a DoughShape>,
    /// Panel caption.
    pub title: String,
    /// Reached: the outline is green, else red.
    pub reached: bool,
}

/// Many runs at a glance (a batch of Fig. 9.17): one small panel per cell, `cols` to a row, each
/// the end shape (filled, green when the target was reached, red when not) over its target
/// (black) on the plate.
pub fn shapes_grid(path: &Path, cells: &[GridCell], plate: [f64; 2], cols: usize) -> Result<()> {
    let text = font_ok();
    let cols = cols.clamp(1, cells.len().max(1));
    let rows = cells.len().div_ceil(cols).max(1);
    let (pw, ph) = (240u32, 200u32);
    let root = BitMapBackend::new(path, (pw * cols as u32, ph * rows as u32)).into_drawing_area();
    root.fill(&WHITE).context("figure")?;
    let (w, h) = (0.5 * plate[0], 0.5 * plate[1]);
    let err = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("figure {}: {e:?}", path.display());
    for (panel, cell) in root.split_evenly((rows, cols)).iter().zip(cells) {
        let mut b = ChartBuilder::on(panel);
        b.margin(6);
        if text {
            b.caption(&cell.title, ("sans-serif", 13));
        }
        let mut chart = b
            .build_cartesian_2d(-w..w, -h..h)
            .map_err(|e| anyhow::anyhow!("figure {}: {e}", path.display()))?;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(-w, -h), (w, h)],
                RGBColor(200, 200, 200).stroke_width(1),
            )))
            .map_err(err)?;
        let (fill, line) = if cell.reached {
            (RGBColor(190, 235, 190), RGBColor(0, 140, 0))
        } else {
            (RGBColor(255, 190, 190), RED)
        };
        if let Some(s) = cell.shape {
            chart
                .draw_series(std::iter::once(Polygon::new(outline(s), fill.filled())))
                .map_err(err)?;
            chart
                .draw_series(LineSeries::new(outline(s), line.stroke_width(2)))
                .map_err(err)?;
        }
        if let Some(t) = cell.target {
            chart
                .draw_series(LineSeries::new(outline(t), BLACK.stroke_width(1)))
                .map_err(err)?;
        }
    }
    root.present()
        .map_err(|e| anyhow::anyhow!("figure {}: {e}", path.display()))?;
    Ok(())
}

/// The score table of one decision as a heatmap (Fig. 9.16): columns the angles, rows the
/// heights; white is a low score, dark blue a high one, grey not predictable or infeasible, the
/// chosen (highest-scoring) cell circled red.
pub fn score_table(
    path: &Path,
    table: &ScoreTable,
    chosen: Option<(usize, usize)>,
    title: &str,
) -> Result<()> {
    let text = font_ok();
    let (nh, na) = (table.heights_m.len(), table.angles_deg.len());
    let root = BitMapBackend::new(path, (640, 420)).into_drawing_area();
    root.fill(&WHITE).context("figure")?;
    let mut b = ChartBuilder::on(&root);
    b.margin(12);
    if text {
        b.caption(title, ("sans-serif", 18))
            .x_label_area_size(35)
            .y_label_area_size(55);
    }
    let mut chart = b
        .build_cartesian_2d(0.0..na as f64, 0.0..nh as f64)
        .map_err(|e| anyhow::anyhow!("figure {}: {e}", path.display()))?;
    if text {
        let angles = table.angles_deg.clone();
        let heights = table.heights_m.clone();
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(na)
            .y_labels(nh)
            .x_label_formatter(&|x| {
                let j = x.floor() as usize;
                angles.get(j).map(|a| format!("{a:.0}")).unwrap_or_default()
            })
            .y_label_formatter(&|y| {
                let i = y.floor() as usize;
                heights
                    .get(i)
                    .map(|h| format!("{:.0}", h * 1e3))
                    .unwrap_or_default()
            })
            .x_desc("local angle of travel (deg from the longest ray)")
            .y_desc("height (mm)")
            .draw()
            .map_err(|e| anyhow::anyhow!("figure: {e}"))?;
    }
    let scores: Vec<f64> = (0..nh)
        .flat_map(|i| (0..na).map(move |j| (i, j)))
        .filter_map(|(i, j)| table.score(i, j))
        .collect();
    let lo = scores.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let err = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("figure {}: {e:?}", path.display());
    for i in 0..nh {
        for j in 0..na {
            let c = match table.score(i, j) {
                Some(s) => {
                    let t = if hi > lo { (s - lo) / (hi - lo) } else { 1.0 };
                    let mix = |a: f64, b: f64| (a + t * (b - a)) as u8;
                    RGBColor(mix(255.0, 10.0), mix(255.0, 40.0), mix(255.0, 140.0))
                }
                None => RGBColor(200, 200, 200),
            };
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(j as f64, i as f64), (j as f64 + 1.0, i as f64 + 1.0)],
                    c.filled(),
                )))
                .map_err(err)?;
        }
    }
    if let Some((i, j)) = chosen {
        chart
            .draw_series(std::iter::once(Circle::new(
                (j as f64 + 0.5, i as f64 + 0.5),
                10,
                RED.filled(),
            )))
            .map_err(err)?;
    }
    root.present()
        .map_err(|e| anyhow::anyhow!("figure {}: {e}", path.display()))?;
    Ok(())
}

/// Cost and IoU per action: point 0 is the first observation, point k the observation after
/// action k. `predicted[k]` is the cost the planner predicted for action k + 1 from observation
/// k, drawn as a dashed segment from that observation, so that the gap between the dashed end
/// and the solid line is the prediction's error in cost. The black line is the saturation below
/// which the cost counts as zero.
pub fn cost_iou(
    path: &Path,
    cost: &[f64],
    iou: &[f64],
    predicted: &[f64],
    saturation: f64,
) -> Result<()> {
    let text = font_ok();
    let n = cost.len().max(iou.len()).max(predicted.len() + 1).max(2);
    let root = BitMapBackend::new(path, (640, 400)).into_drawing_area();
    root.fill(&WHITE).context("figure")?;
    let mut b = ChartBuilder::on(&root);
    b.margin(12);
    if text {
        b.caption("cost and IoU per action", ("sans-serif", 18))
            .x_label_area_size(30)
            .y_label_area_size(40);
    }
    let last = (n - 1) as f64;
    let mut chart = b
        .build_cartesian_2d(-0.1..last + 0.1, 0.0..1.0)
        .map_err(|e| anyhow::anyhow!("figure {}: {e}", path.display()))?;
    if text {
        // Actions are whole: a tick per action (at most 13 labels), none between.
        chart
            .configure_mesh()
            .x_desc("actions")
            .x_labels(n.min(13))
            .x_label_formatter(&|x| format!("{:.0}", x))
            .disable_x_mesh()
            .draw()
            .map_err(|e| anyhow::anyhow!("figure: {e}"))?;
    }
    let err = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("figure {}: {e:?}", path.display());
    let line = |v: &[f64]| {
        v.iter()
            .enumerate()
            .map(|(i, &c)| (i as f64, c))
            .collect::<Vec<_>>()
    };
    for (v, color, name) in [(cost, RED, "cost"), (iou, BLUE, "IoU")] {
        let s = chart
            .draw_series(LineSeries::new(line(v), color.stroke_width(2)))
            .map_err(err)?;
        if text {
            s.label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart
            .draw_series(
                line(v)
                    .into_iter()
                    .map(|p| Circle::new(p, 3, color.filled())),
            )
            .map_err(err)?;
    }
    let green = RGBColor(0, 140, 0);
    let mut labelled = false;
    for (k, &p) in predicted.iter().enumerate() {
        let Some(&from) = cost.get(k) else { break };
        let s = chart
            .draw_series(DashedLineSeries::new(
                vec![(k as f64, from), ((k + 1) as f64, p)],
                5,
                4,
                green.stroke_width(2),
            ))
            .map_err(err)?;
        if text && !labelled {
            s.label("predicted cost (LUT)").legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], green.stroke_width(2))
            });
            labelled = true;
        }
        chart
            .draw_series(std::iter::once(Cross::new(
                ((k + 1) as f64, p),
                4,
                green.stroke_width(2),
            )))
            .map_err(err)?;
    }
    chart
        .draw_series(LineSeries::new(
            vec![(-0.1, saturation), (last + 0.1, saturation)],
            BLACK.stroke_width(1),
        ))
        .map_err(err)?;
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE)
            .border_style(BLACK)
            .draw()
            .map_err(|e| anyhow::anyhow!("figure: {e}"))?;
    }
    root.present()
        .map_err(|e| anyhow::anyhow!("figure {}: {e}", path.display()))?;
    Ok(())
}

/// Top view of the two holding points' paths of one action (Fig. 9.9): yellow on the primitive,
/// red on the connecting moves, with the dough outline.
pub fn holding_paths(
    path: &Path,
    pin: &PinPath,
    dough: &DoughShape,
    plate: [f64; 2],
    title: &str,
) -> Result<()> {
    let text = font_ok();
    let (w, h) = (0.5 * plate[0] + 0.2, 0.5 * plate[1] + 0.2);
    let root = BitMapBackend::new(path, (640, 560)).into_drawing_area();
    root.fill(&WHITE).context("figure")?;
    let mut b = ChartBuilder::on(&root);
    b.margin(12);
    if text {
        b.caption(title, ("sans-serif", 18))
            .x_label_area_size(30)
            .y_label_area_size(45);
    }
    let mut chart = b
        .build_cartesian_2d(-w..w, -h..h)
        .map_err(|e| anyhow::anyhow!("figure {}: {e}", path.display()))?;
    if text {
        chart
            .configure_mesh()
            .x_desc("x in D (m)")
            .y_desc("y in D (m)")
            .draw()
            .map_err(|e| anyhow::anyhow!("figure: {e}"))?;
    }
    let err = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("figure {}: {e:?}", path.display());
    let (pw, ph) = (0.5 * plate[0], 0.5 * plate[1]);
    chart
        .draw_series(LineSeries::new(
            vec![(-pw, -ph), (pw, -ph), (pw, ph), (-pw, ph), (-pw, -ph)],
            BLACK.stroke_width(1),
        ))
        .map_err(err)?;
    chart
        .draw_series(std::iter::once(Polygon::new(
            outline(dough),
            RGBColor(150, 170, 240).filled(),
        )))
        .map_err(err)?;
    let yellow = RGBColor(230, 190, 0);
    for hand in 0..2 {
        let mut run: Vec<(f64, f64)> = Vec::new();
        let mut phase = None;
        for i in 0..pin.points.len() {
            let (l, r) = pin.holding_points(i);
            let p = if hand == 0 { l } else { r };
            let ph = pin.points[i].phase;
            if phase.is_some() && phase != Some(ph) {
                let c = if phase == Some(PathPhase::Primitive) {
                    yellow
                } else {
                    RED
                };
                chart
                    .draw_series(LineSeries::new(run.clone(), c.stroke_width(2)))
                    .map_err(err)?;
                run = run.last().cloned().into_iter().collect();
            }
            phase = Some(ph);
            run.push((p[0], p[1]));
        }
        let c = if phase == Some(PathPhase::Primitive) {
            yellow
        } else {
            RED
        };
        chart
            .draw_series(LineSeries::new(run, c.stroke_width(2)))
            .map_err(err)?;
    }
    root.present()
        .map_err(|e| anyhow::anyhow!("figure {}: {e}", path.display()))?;
    Ok(())
}
