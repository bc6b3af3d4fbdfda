//! The planner's robot-reach check against the controller that has to follow its routines: every
//! routine the beam search plans on the shipped table, to each of the 23 evaluation targets, from
//! the default ball at the plate's centre and at 12 spots up to 2 cm off it, is run through
//! rt_control's CLIK at 1 kHz, one action after the other from the natural posture, as rt_control
//! would track it. None may fault, and the pin and the grasp must stay within 1 mm of the
//! reference (the CLIK tracks a feasible routine to hundredths of a millimetre; a routine that
//! drives joints into their limits costs millimetres, as the pin is slowed to the joints' limits).
//!
//! `hw_config::reach` is an IK with its own seeds and margins, not the CLIK: this is the check
//! that the two agree on what the planner sends. Its reach grid had 15 degree yaw nodes until
//! 2026-12-24; from a ball 2 cm off centre that let a pass through with the pin held the other way
//! round that the CLIK followed 3.7 mm off (a yaw node 5 degrees from the pose said yes), and the
//! demo's first action 6.7 mm off in the same way.

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use planner::pinpath::{self, PinPathParams};
use planner::{Planner, PlannerConfig};
use rt_control::clik::{Grasp, JointVec, PinReference};
use rt_control::controller::Kinematics;

/// Largest pin position and grasp (relative position) error along a routine, metres.
const TOLERANCE: f64 = 1e-3;

/// How one plan fared in the CLIK.
#[derive(Debug, Default)]
struct Tracked {
    steps: usize,
    other_sense: usize,
    worst_pin: f64,
    worst_grasp: f64,
    /// What went wrong, one line per step.
    faults: Vec<String>,
}

/// Plans from `start` to `target` and runs every step's routine through a CLIK that starts at
/// the natural posture with the grasp captured there, as rt_control's does.
fn track_plan(
    map: &HardwareMap,
    lut: &planner::lut::Lut,
    target: &str,
    start: &DoughShape,
) -> Tracked {
    let goal =
        planner::target::parse_state(target, map.dough.n_radii, map.dough.volume, 0.01).unwrap();
    let planner = Planner::new(lut.clone(), &goal, map, PlannerConfig::default()).unwrap();
    let plan = planner.plan(start, true).unwrap();
    let kin = Kinematics::from_map(map, &hw_config::model::rodyman_urdf()).unwrap();
    let mut clik = kin.clik;
    let mut q = JointVec::from_fn(|i, _| map.gains.posture[i]);
    let hands = clik.hands(&q);
    clik.set_grasp(Grasp::capture(&hands, map.rolling_pin.grip_separation));
    let dt = clik.settings().dt;
    let params = PinPathParams::from_map(map);
    let mut dq = JointVec::zeros();
    let mut dough = start.clone();
    let mut t = Tracked {
        steps: plan.steps.len(),
        ..Tracked::default()
    };
    for (k, step) in plan.steps.iter().enumerate() {
        if (step.pin_yaw - pinpath::axis_yaw(step.action.angle)).abs() > 1e-9 {
            t.other_sense += 1;
        }
        let path = pinpath::plan(&params, &dough, step.action, step.pin_yaw, None).unwrap();
        let (mut pin, mut grasp) = (0.0f64, 0.0f64);
        for i in 0..path.points.len() {
            let r = PinReference::from_sample(&path.pin_sample(i)).unwrap();
            match clik.step(&q, &dq, &r) {
                Ok(s) => {
                    dq = s.dq;
                    q += s.dq * dt;
                    pin = pin.max(s.errors.pin_position);
                    grasp = grasp.max(s.errors.relative_position);
                }
                Err(e) => {
                    t.faults.push(format!(
                        "step {k}: {e} at sample {i} of {}",
                        path.points.len()
                    ));
                    return t;
                }
            }
        }
        if pin > TOLERANCE || grasp > TOLERANCE {
            t.faults.push(format!(
                "step {k} (height {:.1} mm, angle {:.1} deg, pin axis {:.1} deg): pin {:.2} mm, \
                 grasp {:.2} mm off",
                step.action.height * 1e3,
                step.action.angle.to_degrees(),
                step.pin_yaw.to_degrees(),
                pin * 1e3,
                grasp * 1e3
            ));
        }
        t.worst_pin = t.worst_pin.max(pin);
        t.worst_grasp = t.worst_grasp.max(grasp);
        dough = step.predicted.clone();
    }
    t
}

#[test]
fn rt_controls_clik_follows_every_routine_the_planner_sends_within_a_millimetre() {
    let map = HardwareMap::default_map();
    let lut = planner::lut::Lut::read(tests::root().join("planner/data/default.lut")).unwrap();
    let ball = DoughShape::ball(map.dough.volume, map.dough.n_radii);
    let mut cases: Vec<(String, [f64; 2])> = Vec::new();
    for target in planner::target::evaluation_targets() {
        cases.push((target.clone(), [0.0, 0.0]));
        for dx in [-0.02, -0.01, 0.01, 0.02] {
            for dy in [-0.02, 0.0, 0.02] {
                cases.push((target.clone(), [dx, dy]));
            }
        }
    }
    // Two threads: the machine's two cores (about 30 s of CLIK on one).
    let half = cases.len().div_ceil(2);
    let results: Vec<(String, [f64; 2], Tracked)> = std::thread::scope(|scope| {
        let workers: Vec<_> = cases
            .chunks(half)
            .map(|chunk| {
                let (map, lut, ball) = (&map, &lut, &ball);
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|(target, c)| {
                            let start = DoughShape {
                                center: *c,
                                ..ball.clone()
                            };
                            (target.clone(), *c, track_plan(map, lut, target, &start))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap())
            .collect()
    });
    let steps: usize = results.iter().map(|r| r.2.steps).sum();
    let other: usize = results.iter().map(|r| r.2.other_sense).sum();
    let worst_pin = results.iter().map(|r| r.2.worst_pin).fold(0.0, f64::max);
    let worst_grasp = results.iter().map(|r| r.2.worst_grasp).fold(0.0, f64::max);
    eprintln!(
        "{} plans, {steps} routines ({other} with the pin the other way round): worst pin error \
         {:.3} mm, worst grasp error {:.3} mm",
        results.len(),
        worst_pin * 1e3,
        worst_grasp * 1e3
    );
    let failed: Vec<String> = results
        .iter()
        .filter(|r| !r.2.faults.is_empty())
        .map(|(target, c, t)| format!("{target} from {c:?}: {}", t.faults.join("; ")))
        .collect();
    assert!(failed.is_empty(), "{}", failed.join("\n"));
    assert_eq!(results.len(), 23 * 13);
    assert!(
        steps >= 2 * results.len(),
        "every plan has 2 or more passes"
    );
}
