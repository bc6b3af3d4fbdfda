//! The picture a person looks at to see what perception did: on the left the camera frame with
//! the detected markers outlined and labelled, on the right the metric top view with the dough
//! contour, the centroid and the N radii (ray 0, the longest, highlighted).

use crate::pipeline::{ChannelOrder, FrameView, Observation, Perception};
use crate::PerceptionError;
use opencv::core::{self as cvcore, Mat, Point, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;

fn bgr(r: f64, g: f64, b: f64) -> Scalar {
    Scalar::new(b, g, r, 0.0)
}

fn pt(p: [f64; 2]) -> Point {
    Point::new(p[0].round() as i32, p[1].round() as i32)
}

/// Draws the debug picture (BGR, ready for `imwrite`) of the last `process` call on `frame`;
/// `obs` is that call's result when it succeeded.
pub fn debug_image(
    p: &Perception,
    frame: &FrameView,
    obs: Option<&Observation>,
    status_line: &str,
) -> Result<Mat, PerceptionError> {
    let (w, h) = (frame.width, frame.height);
    let flat = Mat::new_rows_cols_with_data(h as i32, (w * 3) as i32, &frame.color[..w * h * 3])?;
    let color = flat.reshape(3, h as i32)?;
    let mut left = Mat::default();
    match frame.order {
        ChannelOrder::Rgb => imgproc::cvt_color(&color, &mut left, imgproc::COLOR_RGB2BGR, 0)?,
        ChannelOrder::Bgr => color.copy_to(&mut left)?,
    }
    let trace = p.trace();
    for (id, c) in &trace.markers {
        let mut poly = Vector::<Point>::new();
        for q in c {
            poly.push(pt(*q));
        }
        let mut polys = Vector::<Vector<Point>>::new();
        polys.push(poly);
        imgproc::polylines(
            &mut left,
            &polys,
            true,
            bgr(0.0, 220.0, 0.0),
            3,
            imgproc::LINE_AA,
            0,
        )?;
        imgproc::circle(
            &mut left,
            pt(c[0]),
            6,
            bgr(255.0, 0.0, 0.0),
            -1,
            imgproc::LINE_AA,
            0,
        )?;
        imgproc::put_text(
            &mut left,
            &format!("id {id}"),
            pt([c[0][0], c[0][1] - 10.0]),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.9,
            bgr(220.0, 0.0, 0.0),
            2,
            imgproc::LINE_AA,
            false,
        )?;
    }
    let view = *p.top_view();
    let (rows, cols) = (view.ny as i32, view.nx as i32);
    // Left panel scaled to the top view's height.
    let s = rows as f64 / h as f64;
    let mut left_s = Mat::default();
    imgproc::resize(
        &left,
        &mut left_s,
        Size::new((w as f64 * s).round() as i32, rows),
        0.0,
        0.0,
        imgproc::INTER_AREA,
    )?;
    let top = p.top_view_image(&color)?;
    let mut right = if let Some(top) = top.filter(|t| t.rows() == rows && t.cols() == cols) {
        let mut r = Mat::default();
        match frame.order {
            ChannelOrder::Rgb => imgproc::cvt_color(&top, &mut r, imgproc::COLOR_RGB2BGR, 0)?,
            ChannelOrder::Bgr => top.copy_to(&mut r)?,
        }
        r
    } else {
        Mat::new_rows_cols_with_default(rows, cols, cvcore::CV_8UC3, Scalar::all(40.0))?
    };
    if !trace.contour.is_empty() {
        let mut poly = Vector::<Point>::new();
        for q in &trace.contour {
            poly.push(pt(*q));
        }
        let mut polys = Vector::<Vector<Point>>::new();
        polys.push(poly);
        imgproc::polylines(
            &mut right,
            &polys,
            true,
            bgr(0.0, 230.0, 0.0),
            2,
            imgproc::LINE_AA,
            0,
        )?;
    }
    if let Some(o) = obs {
        let c = view.to_px(o.shape.center[0], o.shape.center[1]);
        for k in (0..o.shape.n()).rev() {
            let tip = o.shape.ray_tip(k);
            let t = view.to_px(tip[0], tip[1]);
            let (col, th) = if k == 0 {
                (bgr(255.0, 230.0, 0.0), 3)
            } else {
                (bgr(230.0, 40.0, 40.0), 1)
            };
            imgproc::line(&mut right, pt(c), pt(t), col, th, imgproc::LINE_AA, 0)?;
        }
        imgproc::circle(
            &mut right,
            pt(c),
            5,
            bgr(255.0, 230.0, 0.0),
            -1,
            imgproc::LINE_AA,
            0,
        )?;
        let txt = format!(
            "c=({:.1},{:.1}) mm  theta={:.1} deg  h={:.1} mm  A={:.1} cm2",
            o.shape.center[0] * 1e3,
            o.shape.center[1] * 1e3,
            o.shape.theta.to_degrees(),
            o.shape.thickness * 1e3,
            o.area * 1e4
        );
        imgproc::put_text(
            &mut right,
            &txt,
            Point::new(10, rows - 14),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.6,
            bgr(0.0, 0.0, 0.0),
            2,
            imgproc::LINE_AA,
            false,
        )?;
    }
    imgproc::put_text(
        &mut right,
        status_line,
        Point::new(10, 26),
        imgproc::FONT_HERSHEY_SIMPLEX,
        0.7,
        bgr(200.0, 0.0, 0.0),
        2,
        imgproc::LINE_AA,
        false,
    )?;
    let mut out = Mat::default();
    cvcore::hconcat2(&left_s, &right, &mut out)?;
    Ok(out)
}
