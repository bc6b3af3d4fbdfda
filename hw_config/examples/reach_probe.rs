use hw_config::map::HardwareMap;
use hw_config::reach::{PinReach, ReachGrid};
fn main() {
    let map = HardwareMap::default_map();
    let r = PinReach::new(&map, &hw_config::model::rodyman_urdf()).unwrap();
    let g = ReachGrid::around_plate([0.2, 0.15], 0.3, 0.15);
    for yaw_deg in [0.0f64, 45.0, 90.0, -45.0] {
        for z in [0.02, 0.08] {
            let t = std::time::Instant::now();
            let mut n = 0;
            println!("yaw {yaw_deg} z {z}");
            for iy in (0..g.xy_count[1]).rev().step_by(2) {
                let mut line = String::new();
                for ix in (0..g.xy_count[0]).step_by(2) {
                    let p = [g.xy_min[0] + ix as f64 * g.xy_step, g.xy_min[1] + iy as f64 * g.xy_step, z];
                    let s = r.solve(p, yaw_deg.to_radians());
                    n += 1;
                    let on_plate = p[0].abs() <= 0.2 && p[1].abs() <= 0.15;
                    line.push(match (s.reached(), on_plate) { (true, true) => '#', (true, false) => '+', (false, true) => 'X', (false, false) => '.' });
                }
                println!("{line}");
            }
            println!("{} solves, {:.1} us each", n, t.elapsed().as_secs_f64() * 1e6 / n as f64);
        }
    }
}
