//! The planner process's stop rule (`planner::monitor::overworked`) on what it observes over
//! iceoryx2: a world in which, near the target, a pass stops changing the dough, far from what
//! the LUT predicted. The process must stop before another pass, say why and publish `Failed`.
//! Its own binary: the planner's services are the stack's global names.

use hw_config::dough::DoughShape;
use ipc_schema::PlanPhase;
use planner::process::ProcessOptions;
use tests::planner_world::{run_world, standin_action, standin_options, standin_target_cost};

#[test]
fn a_pass_that_changes_nothing_stops_the_planner_before_another_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let ball = DoughShape::ball(300e-6, 36);
    let opts = ProcessOptions {
        node_name: "plan_process_overworked_planner".into(),
        ..standin_options(dir.path(), &ball, 400)
    };
    // The world follows the model until the dough is near the target; from then on a pass
    // changes nothing (the pin rides over the dough: a height calibration gone wrong).
    let model = standin_target_cost();
    let mut followed = 0;
    let run = run_world(opts, ball.clone(), |y, st| {
        if model.cost(y).raw < 0.45 {
            y.clone()
        } else {
            followed += 1;
            standin_action(y, st)
        }
    });
    let e = format!("{:#}", run.outcome.expect_err("the planner stops"));
    // One pass with no effect, and no second one.
    assert_eq!(run.actions, followed + 1, "{e}");
    assert!(
        e.contains(&format!("stopped after action {}", followed + 1)),
        "{e}"
    );
    assert!(e.contains("did not lower the cost"), "{e}");
    let st = run.last_status.unwrap();
    assert_eq!(st.phase, PlanPhase::Failed.code());
    // The status carries the observed cost the reason names.
    assert!(
        e.contains(&format!("-> {:.3}", st.cost)),
        "{e} / {}",
        st.cost
    );
}
