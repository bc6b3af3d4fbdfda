//! Debug: ball slump, radius vs Huppert.
use dough_sim::scenario::InitialShape;
use dough_sim::sph::{Sim, SolverParams, Wall};
use dough_sim::transition::{describe_particles, particles_for};
use nalgebra::Vector3;
fn main() {
    let a: Vec<f64> = std::env::args().skip(1).filter_map(|s| s.parse().ok()).collect();
    let params = SolverParams { particle_radius: a[0], viscosity: a[1], ..SolverParams::default() };
    let vol0 = a[2];
    let (pts, vol) = particles_for(&InitialShape::Ball { volume: vol0 }, params.spacing());
    let plate = Wall::Plane { point: Vector3::zeros(), normal: Vector3::z(), velocity: Vector3::zeros() };
    let mut sim = Sim::new(params.clone(), pts, vol * params.density, vec![plate]).unwrap();
    let t = std::time::Instant::now();
    let mut next = 0.25;
    while sim.time < a[3] {
        sim.step().unwrap();
        if sim.time >= next {
            next *= 1.5;
            let s = describe_particles(&sim.x, params.spacing(), 36, vol).unwrap();
            let r = (s.area() / std::f64::consts::PI).sqrt();
            let hup = 0.894 * (params.density * 9.81 * vol.powi(3) * sim.time / (3.0 * params.viscosity)).powf(0.125);
            let zmax = sim.x.iter().map(|x| x.z).fold(0.0, f64::max);
            println!("t {:.3} r {:.4} huppert {:.4} ratio {:.3} h {:.4} zmax {:.4} volerr {:.4} proj {} wall {:.1}s", sim.time, r, hup, r / hup, s.thickness, zmax, sim.measured_volume()/vol - 1.0, sim.stats.wall_projections, t.elapsed().as_secs_f64());
        }
    }
    println!("{:?}", sim.stats);
}
