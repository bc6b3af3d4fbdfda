use hw_config::map::HardwareMap;
use hw_config::reach::PinReach;
fn main() {
    let map = HardwareMap::default_map();
    let r = PinReach::new(&map, &hw_config::model::rodyman_urdf()).unwrap();
    println!("ball volume {} pass margin {} pin r {} clearance {} ready {:?} final {:?}", map.dough.volume, map.pin_path.pass_margin, map.rolling_pin.radius, map.pin_path.clearance, map.pin_path.ready_position_in_plate, map.pin_path.final_position_in_plate);
    for z in [0.02, 0.05, 0.08] {
        for yaw in [90.0f64, -90.0] {
            let mut line = String::new();
            for i in 0..21 {
                let x = i as f64 * 0.01;
                let s = r.solve([x, 0.0, z], yaw.to_radians());
                line.push(if s.reached() { '#' } else { 'X' });
            }
            println!("z {z} yaw {yaw}: x 0..0.20 {line}");
        }
    }
}
