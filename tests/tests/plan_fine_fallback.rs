//! The planner's fallback search over a finer action lattice (`search.fine_*`): used only when
//! the grid's search finds nothing predicted to improve, on the shipped LUT.

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use planner::lut::Lut;
use planner::{Planner, PlannerConfig};

/// The plant's dough after the default demo's third pass (a run of 2026-12-15: ground truth of
/// `plant/pass_03.json`), where the grid search stops short of the target.
fn after_three_passes() -> DoughShape {
    let radii = vec![
        0.09950017161590094,
        0.09228372271919853,
        0.08406562516710567,
        0.07880658941119502,
        0.07377616475838311,
        0.07484694571165451,
        0.08056290879176253,
        0.08041790889007507,
        0.08267235351103493,
        0.0811274755321414,
        0.08160661973101337,
        0.08635411964687294,
        0.08624328927014016,
        0.08721181094402088,
        0.09032836457840883,
        0.08621438514558388,
        0.0922312378448104,
        0.08828757031969767,
        0.09263670426547595,
        0.08615769812758542,
        0.07770248105141817,
        0.0778527488964395,
        0.07790267333611671,
        0.07368280288163893,
        0.07201117546597939,
        0.0742255516848617,
        0.0767903710362989,
        0.0858670395787536,
        0.09258388498589915,
        0.09029809389521164,
        0.08245510434863927,
        0.08132089989965814,
        0.08264690368100772,
        0.08204459456423988,
        0.08519552507859879,
        0.08924616957829297,
    ];
    DoughShape {
        center: [-0.0037146815946828187, -0.004492288450243663],
        theta: 0.1398833840491597,
        radii,
        thickness: 0.013798309984827513,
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
    cfg.search.fine_angle_subdivisions = fine.0;
    cfg.search.fine_height_subdivisions = fine.1;
    Planner::new(lut, &target, &map, cfg).unwrap()
}

#[test]
fn the_finer_lattice_is_searched_only_when_the_grid_finds_nothing() {
    let y = after_three_passes();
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
