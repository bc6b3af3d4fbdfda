//! The planner process when its first decision finds no action worth taking: it publishes
//! `Failed`, says why, and leaves that decision's score table in its log directory
//! (`final_decision.json`, drawn by the demo report) so the reason can be looked at.
//! A log that cannot be written does not change why the run ended. Its own binary: the
//! planner's services are the stack's global names.

use hw_config::dough::DoughShape;
use ipc_schema::PlanPhase;
use planner::process::{FinalDecisionLog, ProcessOptions};
use tests::planner_world::{run_world, standin_action, standin_options};

#[test]
fn a_planner_that_finds_no_action_says_so_and_logs_the_decision_that_found_none() {
    let dir = tempfile::tempdir().unwrap();
    let log_dir = tempfile::tempdir().unwrap();
    let ball = DoughShape::ball(300e-6, 36);
    // No pass gains a whole cost unit, under either reading of the table.
    let cfg = dir.path().join("strict.toml");
    std::fs::write(&cfg, "[search]\nmin_gain = 1.0\n").unwrap();
    let opts = ProcessOptions {
        node_name: "plan_process_no_action_planner".into(),
        beam: false,
        config: Some(cfg),
        log_dir: Some(log_dir.path().to_path_buf()),
        ..standin_options(dir.path(), &ball, 100)
    };
    let run = run_world(opts, ball.clone(), standin_action);
    let e = format!("{:#}", run.outcome.expect_err("the planner stops"));
    assert!(e.contains("no action to take"), "{e}");
    assert_eq!(run.actions, 0);
    let st = run.last_status.unwrap();
    assert_eq!(st.phase, PlanPhase::Failed.code());
    let text = std::fs::read_to_string(log_dir.path().join("final_decision.json")).unwrap();
    let d: FinalDecisionLog = serde_json::from_str(&text).unwrap();
    assert_eq!(d.after_actions, 0);
    assert!(d.reason.starts_with("no action improves"), "{}", d.reason);
    assert!(e.contains(&d.reason), "{e}");
    // The decision on the observed ball over the whole grid, with predictions in it.
    assert!(
        (d.table.cost_before - st.cost).abs() < 1e-9,
        "{} vs {}",
        d.table.cost_before,
        st.cost
    );
    assert_eq!((d.table.cost.len(), d.table.cost[0].len()), (7, 8));
    assert!(d.table.cost.iter().flatten().any(Option::is_some));
    // No executed decision: nothing else was logged.
    let other = std::fs::read_dir(log_dir.path())
        .unwrap()
        .filter(|f| f.as_ref().unwrap().file_name() != "final_decision.json")
        .count();
    assert_eq!(other, 0);

    // Again, in the same binary (the services are global names, so not in parallel), where that
    // log cannot be written: a directory stands at its path. The run ends for the same reason,
    // not for the log, and the directory is left as it was.
    let blocked = tempfile::tempdir().unwrap();
    let in_the_way = blocked.path().join("final_decision.json");
    std::fs::create_dir(&in_the_way).unwrap();
    let opts = ProcessOptions {
        node_name: "plan_process_no_action_planner_blocked".into(),
        beam: false,
        config: Some(dir.path().join("strict.toml")),
        log_dir: Some(blocked.path().to_path_buf()),
        ..standin_options(dir.path(), &ball, 100)
    };
    let run = run_world(opts, ball.clone(), standin_action);
    let e2 = format!("{:#}", run.outcome.expect_err("the planner stops"));
    assert!(
        e2.contains("no action to take") && e2.contains(&d.reason),
        "{e2}"
    );
    assert!(!e2.contains("writing"), "{e2}");
    assert_eq!(run.last_status.unwrap().phase, PlanPhase::Failed.code());
    assert!(in_the_way.is_dir());
    assert_eq!(std::fs::read_dir(&in_the_way).unwrap().count(), 0);
}
