//! Shared helpers of the perception tests: render a simulated head-camera frame with exact ground
//! truth, run the pipeline on it, and measure the errors the targets are stated in.
#![allow(dead_code)]

use hw_config::dough::DoughShape;
use hw_config::plate::{CameraConfig, PlateConfig};
use perception::{
    ChannelOrder, FrameView, Observation, Perception, PerceptionConfig, PerceptionError,
};
use sim_camera::{render, Camera, Dough, RenderOptions, Scene};

/// A rendered frame and what it shows.
pub struct Rendered {
    pub camera: Camera,
    pub rgb: Vec<u8>,
    pub depth: Vec<u16>,
}

/// The head camera moved to `pos`, looking at `target`.
pub fn camera_at(pos: [f64; 3], target: [f64; 3]) -> Camera {
    let c = CameraConfig::default();
    Camera::look_at(
        c.width as usize,
        c.height as usize,
        c.intrinsics,
        pos,
        target,
    )
    .unwrap()
}

/// A scene of the default plate holding `doughs`, with depth noise of the head camera.
pub fn scene(doughs: Vec<Dough>) -> Scene {
    let mut s = Scene::new(PlateConfig::default()).unwrap();
    s.doughs = doughs;
    s.depth_noise = CameraConfig::default().depth_noise;
    s
}

pub fn shoot(scene: &Scene, camera: &Camera, seed: u64) -> Rendered {
    let (w, h) = (camera.width, camera.height);
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![0u16; w * h];
    let opts = RenderOptions {
        seed,
        ..RenderOptions::default()
    };
    render(scene, camera, &opts, &mut rgb, Some(&mut depth)).unwrap();
    Rendered {
        camera: camera.clone(),
        rgb,
        depth,
    }
}

/// Runs perception on `r`, with or without its depth.
pub fn perceive(r: &Rendered, with_depth: bool) -> Result<Observation, PerceptionError> {
    let mut p = Perception::new(PerceptionConfig::default()).unwrap();
    let f = FrameView {
        width: r.camera.width,
        height: r.camera.height,
        color: &r.rgb,
        order: ChannelOrder::Rgb,
        depth_mm: with_depth.then_some(&r.depth[..]),
        intrinsics: Some(r.camera.intrinsics),
    };
    p.process(&f)
}

/// Errors of a perceived state against the truth, in the terms.
#[derive(Debug)]
pub struct Errors {
    /// Centre distance, metres.
    pub center: f64,
    /// RMS over the perceived rays of radius_at(perceived) - radius_at(truth), same absolute angle.
    pub radius_rms: f64,
    /// |area - truth area| / truth area.
    pub area_rel: f64,
    /// |thickness - truth thickness|, metres.
    pub thickness: f64,
}

pub fn errors(obs: &Observation, truth: &DoughShape) -> Errors {
    let s = &obs.shape;
    let n = s.n();
    let rms = ((0..n)
        .map(|k| {
            let a = s.ray_angle(k);
            (s.radius_at(a) - truth.radius_at(a)).powi(2)
        })
        .sum::<f64>()
        / n as f64)
        .sqrt();
    Errors {
        center: (s.center[0] - truth.center[0]).hypot(s.center[1] - truth.center[1]),
        radius_rms: rms,
        area_rel: (obs.area - truth.area()).abs() / truth.area(),
        thickness: (s.thickness - truth.thickness).abs(),
    }
}
