//! The planner process loop (`planner::process::run`) over real iceoryx2 services, against the
//! stand-in world of `tests::planner_world::run_world`: perception publishes the dough state,
//! rt_control consumes the ToolPath chunks and reports its progress in RobotState. The world
//! deforms the dough with the analytic stand-in model (TEST FIXTURE, the same model the test LUT
//! was built with), and after every action it first publishes a STALE observation (a frame taken
//! before the action ended, with a wrong shape) that the planner must ignore, then the fresh one.

use hw_config::dough::DoughShape;
use ipc_schema::PlanPhase;
use planner::process::ProcessOptions;
use tests::planner_world::{
    decision_log, run_world, standin_action, standin_options, standin_target_cost,
};

#[test]
fn the_planner_process_streams_contiguous_paths_ignores_stale_frames_and_reaches_the_target() {
    let dir = tempfile::tempdir().unwrap();
    let ball = DoughShape::ball(300e-6, 36);
    let log_dir = tempfile::tempdir().unwrap();
    let opts = ProcessOptions {
        node_name: "plan_process_test_planner".into(),
        log_dir: Some(log_dir.path().to_path_buf()),
        ..standin_options(dir.path(), &ball, 400)
    };
    let run = run_world(opts, ball.clone(), standin_action);
    let outcome = run.outcome.expect("the planner reaches the target");
    let y = run.dough;
    assert!(outcome.actions >= 1 && outcome.actions <= 12);
    assert_eq!(outcome.actions as usize, run.actions);
    assert!(outcome.cost <= 0.1, "final observed cost {}", outcome.cost);
    // The planner's last observation is the world's dough, not the stale bogus frame.
    let model = standin_target_cost();
    assert!((model.cost(&y).raw - outcome.cost).abs() < 1e-9);
    assert_eq!(run.last_status.unwrap().phase, PlanPhase::Done.code());
    // One score table per executed action, each with the chosen cell filled in.
    for k in 1..=outcome.actions {
        let d = decision_log(log_dir.path(), k);
        assert_eq!(d.action_index, k);
        // The first action is the first plan's; every later one follows the monitor's verdict
        // on the observation before it, reason included.
        if k == 1 {
            assert_eq!(d.why, planner::monitor::FIRST_PLAN);
        } else {
            assert!(
                d.why
                    .starts_with("Continue: observation matches the prediction")
                    || (d.why.starts_with("Replan: ") && d.why.len() > "Replan: ".len()),
                "action {k}: {}",
                d.why
            );
        }
        let (i, j) = d.cell;
        assert_eq!(d.table.cost[i][j], Some(d.predicted_cost));
    }
    assert!(!log_dir
        .path()
        .join(format!("decision_{:02}.json", outcome.actions + 1))
        .exists());
    eprintln!(
        "planner process: {} actions, {} replans, final cost {:.3}",
        outcome.actions, outcome.replans, outcome.cost
    );
}
