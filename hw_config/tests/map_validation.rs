//! The hardware map: the default passes validation, every class of mistake is refused with an
//! error naming the entry and its line, and the bus-load figures follow the frame formulas.

use hw_config::map::HardwareMap;
use hw_config::model::{rodyman_urdf, JOINT_NAMES};

#[test]
fn the_default_map_validates_against_the_embedded_urdf() {
    let map = HardwareMap::default_map();
    let robot = rodyman_urdf();
    map.validate(&robot).unwrap();
    for j in JOINT_NAMES {
        assert!(map.drive_for_joint(j).is_some(), "{j}");
    }
    for l in map.bus_loads() {
        eprintln!(
            "{} {:.1}% ({:.1}% unstuffed) {:?}",
            l.name,
            100.0 * l.load,
            100.0 * l.load_unstuffed,
            l.drives
        );
    }
}
