//! Perception accuracy on simulated 1280x960 tilted views against the renderer's exact ground
//! truth (issue 6 targets: centre <= 1 mm, radius RMS <= 1 mm at absolute angles, area <= 2 %,
//! thickness <= 1 mm with depth).

mod perception_common;

use hw_config::dough::DoughShape;
use perception_common::*;
use sim_camera::Dough;

#[test]
fn probe() {
    let truth = DoughShape::ellipse([0.01, -0.005], 0.11, 0.08, 25f64.to_radians(), 36, 0.01);
    let sc = scene(vec![Dough::Slab(truth.clone())]);
    let cam = camera_at([0.0, -0.32, 0.55], [0.0, 0.0, 0.0]);
    let r = shoot(&sc, &cam, 3);
    for d in [false, true] {
        let o = perceive(&r, d).unwrap();
        eprintln!("{:?}\n{:?}", errors(&o, &truth), o.quality);
    }
}
