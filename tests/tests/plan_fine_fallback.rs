//! The planner's fallback search over a finer action lattice (`search.fine_*`): used only when
//! the grid's search finds nothing predicted to improve, on the shipped LUT.

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use planner::lut::Lut;
use planner::{Planner, PlannerConfig};

/// The SPH plant's dough after the fifth pass of a closed-loop `rodyman stretch --target
/// circle:0.18` on the coupled-solver LUT (2026-12-21, plant 3.75 mm particles), planned here
/// towards circle:0.16: the grid's search finds no action predicted to improve from it.
fn stalled_state() -> DoughShape {
    let radii = vec![
        0.11362437945190572,
        0.10693541982791294,
        0.10916755794683224,
        0.10487619694458448,
        0.09610727723740875,
        0.0876959337372326,
        0.09221731208853218,
        0.09526214867911233,
        0.08883723624407211,
        0.08644936005099726,
        0.0889440374223028,
        0.08979500001684815,
        0.09546252031394119,
        0.10137674618949863,
        0.10109715562544139,
        0.10220387369518001,
        0.10613830143020253,
        0.11044564295919711,
        0.09914708333486183,
        0.10031575998553956,
        0.10205730058875599,
        0.10110830201588553,
        0.09751613337627056,
        0.09402139670405812,
        0.0906516850533304,
        0.08954152359112992,
        0.09642462908152219,
        0.0921767933138808,
        0.08795415671310063,
        0.08285199329250906,
        0.08354629751405059,
        0.09473500711635471,
        0.10653277134915007,
        0.10802033403465362,
        0.09947665852379178,
        0.10811872812396431,
    ];
    DoughShape {
        center: [0.00595302634637639, -0.003966892288150141],
        theta: 2.1470888094434812,
        radii,
        thickness: 0.009959859467621113,
    }
}

fn planner(fine: (usize, usize)) -> Planner {
    let lut = Lut::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../planner/data/default.lut"
    ))
    .unwrap();
    let map = HardwareMap::default_map();
    let target = planner::target::parse_state("circle:0.16", 36, map.dough.volume, 0.01).unwrap();
    let mut cfg = PlannerConfig::default();
    // This 10 mm sheet is below circle:0.16's sheet floor (12.9 mm), where the floor leaves no
    // height at all on either lattice; the fallback is studied without it.
    cfg.search.sheet_floor = false;
    cfg.search.fine_angle_subdivisions = fine.0;
    cfg.search.fine_height_subdivisions = fine.1;
    Planner::new(lut, &target, &map, cfg).unwrap()
}

#[test]
fn the_finer_lattice_is_searched_only_when_the_grid_finds_nothing() {
    let y = stalled_state();
    let grid = planner((1, 1)).plan(&y, true).unwrap();
    assert!(
        grid.steps.is_empty() && !grid.reached,
        "{}",
        grid.stop_reason
    );
    let fine = planner((5, 4)).plan(&y, true).unwrap();
    assert!(
        fine.search.contains("finer action lattice"),
        "{}",
        fine.search
    );
    assert!(!fine.steps.is_empty());
    assert!(fine.final_cost().raw < grid.final_cost().raw);
    // Its actions are on the lattice (0.5 mm heights), and off the grid's 2 mm.
    let h_mm = fine.steps[0].action.height * 1e3;
    assert!(
        (h_mm * 2.0 - (h_mm * 2.0).round()).abs() < 1e-6,
        "{h_mm} mm"
    );
    // From the ball the grid finds a plan, so the fallback is not used and the plan is the grid's.
    let ball = DoughShape::ball(300e-6, 36);
    let a = planner((1, 1)).plan(&ball, true).unwrap();
    let b = planner((5, 4)).plan(&ball, true).unwrap();
    assert_eq!(a, b);
}
