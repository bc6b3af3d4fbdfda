//! Debug: a block resting on the plate.
use dough_sim::sph::{Sim, SolverParams, Wall};
use nalgebra::Vector3;
fn main() {
    let params = SolverParams { particle_radius: 2e-3, ..SolverParams::default() };
    let s = params.spacing();
    let mut pos = Vec::new();
    for k in 0..5 { for j in 0..10 { for i in 0..10 {
        pos.push(Vector3::new(i as f64 * s, j as f64 * s, (k as f64 + 0.5) * s));
    }}}
    let vol = pos.len() as f64 * s * s * s;
    let plate = Wall::Plane { point: Vector3::zeros(), normal: Vector3::z(), velocity: Vector3::zeros() };
    let mut sim = Sim::new(params.clone(), pos, vol * params.density, vec![plate]).unwrap();
    for it in 0..200 {
        let dt = sim.step().unwrap();
        if it % 20 == 0 {
            let zmin = sim.x.iter().map(|x| x.z).fold(1.0, f64::min);
            let zmax = sim.x.iter().map(|x| x.z).fold(0.0, f64::max);
            let pmax = sim.p.iter().cloned().fold(0.0, f64::max);
            let rmin = sim.rho.iter().cloned().fold(1e9, f64::min);
            let rmax = sim.rho.iter().cloned().fold(0.0, f64::max);
            println!("t {:.3} dt {:.4} zmin {:.4} zmax {:.4} pmax {:.1} rho {:.1}..{:.1} proj {} vol {:.4}", sim.time, dt, zmin/s, zmax/s, pmax, rmin, rmax, sim.stats.wall_projections, sim.measured_volume()/vol);
        }
    }
    println!("{:?}", sim.stats);
}
