//! The figures of the demo report, drawn from the monitor's history: dough shapes over the target
//! (Fig. 9.17), the planner's score tables (Fig. 9.16), the holding points' paths (Fig. 9.8/9.9),
//! joint positions against their limits, tracking error, loop jitter and compute time, and
//! perception latency.

use std::path::Path;

use anyhow::{Context, Result};
use hw_config::dough::DoughShape;
use nalgebra::{Point3, UnitQuaternion, Vector3};
use planner::process::{decision_log_stem, DECISION_LOG_PREFIX, FINAL_DECISION_STEM};

use super::monitor::Monitor;
use super::plots::{histogram, line_plot, Series};
use super::report::Figure;

/// The pin's axis in its own frame (rt_control::clik's convention, which the planner's ToolPath
/// follows: x along the pin from the left holding point to the right one, z up).
pub const PIN_AXIS_LOCAL: [f64; 3] = [1.0, 0.0, 0.0];

fn outline(s: &DoughShape, name: &str, reference: bool) -> Series {
    // Millimetres, closed.
    let mut pts: Vec<(f64, f64)> = s
        .boundary()
        .iter()
        .map(|p| (p[0] * 1e3, p[1] * 1e3))
        .collect();
    if let Some(&first) = pts.first() {
        pts.push(first);
    }
    Series {
        name: name.into(),
        points: pts,
        reference,
    }
}

fn fig(figures: &mut Vec<Figure>, title: &str, file: &str, caption: &str) {
    figures.push(Figure {
        title: title.into(),
        file: file.into(),
        caption: caption.into(),
    });
}

/// One of the planner's decision logs (`decision_NN.json`, `final_decision.json`); an error that
/// names the file when it cannot be read or parsed.
fn read_log<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    std::fs::read_to_string(path)
        .map_err(anyhow::Error::from)
        .and_then(|t| serde_json::from_str(&t).map_err(anyhow::Error::from))
        .with_context(|| format!("score table {} unreadable", path.display()))
}

/// `DIR/final_decision.json` (the planner's decision that found no action) drawn as
/// `DIR/final_decision.png`; None when the planner wrote none (it stopped otherwise).
fn final_decision(dir: &Path) -> Result<Option<planner::process::FinalDecisionLog>> {
    let path = dir.join(format!("{FINAL_DECISION_STEM}.json"));
    if !path.is_file() {
        return Ok(None);
    }
    let d: planner::process::FinalDecisionLog = read_log(&path)?;
    let title = format!(
        "Decision after action {}: no action (cost {:.3})",
        d.after_actions, d.table.cost_before
    );
    crate::figures::score_table(
        &dir.join(format!("{FINAL_DECISION_STEM}.png")),
        &d.table,
        None,
        &title,
    )?;
    Ok(Some(d))
}

/// Draws every figure into `out`, appending their entries (and notes on what could not be drawn).
pub fn all(
    m: &Monitor,
    target: &DoughShape,
    out: &Path,
    figures: &mut Vec<Figure>,
    notes: &mut Vec<String>,
) -> Result<()> {
    let size = (900, 650);
    // Fig. 9.17: the observed shape after each action over the target (the planner's figure).
    let map = hw_config::map::HardwareMap::default_map();
    let plate = [map.plate.width, map.plate.height];
    let mut observed: Vec<(String, &DoughShape)> = Vec::new();
    if let Some(s) = &m.initial_dough {
        observed.push(("start".into(), s));
    }
    for a in &m.actions {
        if let Some(s) = &a.shape {
            observed.push((
                format!(
                    "after action {} ({:.0} mm, {:.0} deg): cost {:.2}, IoU {:.2}",
                    a.index,
                    a.height * 1e3,
                    a.angle.to_degrees(),
                    a.cost,
                    a.iou
                ),
                s,
            ));
        }
    }
    for (k, (title, s)) in observed.iter().enumerate() {
        let file = format!("shape_{k:02}.png");
        crate::figures::shape_over_target(&out.join(&file), s, target, plate, title)?;
        fig(
            figures,
            &format!("Dough {title} (Fig. 9.17)"),
            &file,
            "Observed by perception (red, first ray as a line) over the target (black).",
        );
    }
    // Point 0 is the first observation, point k the observation after action k.
    let start = m.initial_cost.into_iter();
    let cost: Vec<f64> = start
        .clone()
        .map(|c| c.0)
        .chain(m.actions.iter().map(|a| a.cost))
        .collect();
    let iou: Vec<f64> = start
        .map(|c| c.1)
        .chain(m.actions.iter().map(|a| a.iou))
        .collect();
    // The prediction of action k was made from the observation before it (point k - 1); with
    // no first observation on record the points would be off by one, so none are drawn.
    let predicted: Vec<f64> = if m.initial_cost.is_some() {
        m.actions.iter().map(|a| a.predicted_cost).collect()
    } else {
        Vec::new()
    };
    crate::figures::cost_iou(&out.join("cost_iou.png"), &cost, &iou, &predicted, 0.1)?;
    fig(
        figures,
        "Cost and IoU per action, against the prediction",
        "cost_iou.png",
        "Observed after each action (0: the first observation); the cost saturates to zero below 0.1 (black). \
         Dashed green: the cost the LUT predicted for each action from the observation before it; its end's gap to the red \
         line is the prediction's error in cost (the replanning monitor judges the shapes: chi, centre and angle).",
    );

    // Fig. 9.16: the score table of every executed decision, as the planner logged it.
    let planner_dir = out.join("planner");
    let mut tables = 0;
    if let Ok(rd) = std::fs::read_dir(&planner_dir) {
        let mut files: Vec<_> = rd
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| {
                p.extension().map(|x| x == "json").unwrap_or(false)
                    && p.file_name()
                        .map(|n| n.to_string_lossy().starts_with(DECISION_LOG_PREFIX))
                        .unwrap_or(false)
            })
            .collect();
        files.sort();
        for f in files {
            let d = match read_log::<planner::process::DecisionLog>(&f) {
                Ok(d) => d,
                Err(e) => {
                    notes.push(format!("{e:#}"));
                    continue;
                }
            };
            let name = format!("{}.png", decision_log_stem(d.action_index));
            let title = format!(
                "Decision {}: {:.0} mm at {:.0} deg, predicted cost {:.3}",
                d.action_index,
                d.height_m * 1e3,
                d.angle_deg,
                d.predicted_cost
            );
            crate::figures::score_table(&planner_dir.join(&name), &d.table, Some(d.cell), &title)?;
            let why = if d.why.is_empty() {
                String::new()
            } else {
                format!(" Why this action: {}.", d.why)
            };
            fig(figures, &format!("Score table, action {}", d.action_index), &format!("planner/{name}"),
                &format!("Predicted cost of every (height, angle) action at this decision; the chosen action is circled (Fig. 9.16). Pin axis at {:.0} deg.{why}", d.pin_yaw_deg));
            tables += 1;
        }
    }
    // The decision that found nothing to do, when the planner stopped on one.
    match final_decision(&planner_dir) {
        Ok(Some(d)) => {
            fig(
                figures,
                "Score table of the decision that ended the run",
                &format!("planner/{FINAL_DECISION_STEM}.png"),
                &format!(
                    "Predicted cost of every action the planner could score where it stopped: {}.",
                    d.reason
                ),
            );
            tables += 1;
        }
        Ok(None) => {}
        Err(e) => notes.push(format!("{e:#}")),
    }
    if tables == 0 {
        notes.push("the planner wrote no score-table figures into planner/".into());
    }

    // Fig. 9.8/9.9: holding points' paths in D, coloured by phase.
    let base_to_plate = map.plate_in_base.isometry().inverse();
    let half = 0.5 * map.rolling_pin.grip_separation;
    // Every robot figure from the grasp on: Init's first samples are the joints before their
    // drives report (zeros), not a posture, and measure no tracking error.
    let held = tracked_samples(&m.robot_history);
    let (mut prim_l, mut prim_r, mut conn_l, mut conn_r) = (vec![], vec![], vec![], vec![]);
    for s in &held {
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            s.pin_q[3], s.pin_q[0], s.pin_q[1], s.pin_q[2],
        ));
        let axis = q * Vector3::from(PIN_AXIS_LOCAL);
        let c = Point3::from(s.pin);
        let l = base_to_plate * (c - axis * half);
        let r = base_to_plate * (c + axis * half);
        let primitive =
            ipc_schema::PathPhase::try_from(s.phase) == Ok(ipc_schema::PathPhase::Primitive);
        let (vl, vr) = if primitive {
            (&mut prim_l, &mut prim_r)
        } else {
            (&mut conn_l, &mut conn_r)
        };
        vl.push((l.x * 1e3, l.y * 1e3));
        vr.push((r.x * 1e3, r.y * 1e3));
    }
    let mut paths = vec![outline(target, "target", true)];
    for (name, pts) in [
        ("left hand, primitive", prim_l),
        ("right hand, primitive", prim_r),
        ("left hand, connecting", conn_l),
        ("right hand, connecting", conn_r),
    ] {
        paths.push(Series {
            name: name.into(),
            points: pts,
            reference: false,
        });
    }
    line_plot(
        &out.join("holding_points.png"),
        "Holding points of the rolling pin (plate frame D, measured)",
        "x [mm]",
        "y [mm]",
        &paths,
        (900, 700),
    )?;
    fig(
        figures,
        "Holding-point paths (Fig. 9.8/9.9)",
        "holding_points.png",
        "Both grasp points through forward kinematics of the measured joints.",
    );

    // Joint positions against limits: normalised so 0 and 1 are the URDF limits.
    let robot = hw_config::model::rodyman_urdf();
    let mut jseries = vec![
        Series {
            name: "lower limit".into(),
            points: vec![],
            reference: true,
        },
        Series {
            name: "upper limit".into(),
            points: vec![],
            reference: true,
        },
    ];
    let t_end = held.last().map(|s| s.t).unwrap_or(1.0);
    let t_start = held.first().map(|s| s.t).unwrap_or(0.0);
    jseries[0].points = vec![(t_start, 0.0), (t_end, 0.0)];
    jseries[1].points = vec![(t_start, 1.0), (t_end, 1.0)];
    let mut closest = (f64::INFINITY, "");
    for (j, name) in hw_config::model::JOINT_NAMES.iter().enumerate() {
        let Some(joint) = robot.joints.iter().find(|x| x.name == *name) else {
            continue;
        };
        let (lo, hi) = (joint.limit.lower, joint.limit.upper);
        if hi - lo <= 0.0 {
            continue;
        }
        let pts: Vec<(f64, f64)> = held
            .iter()
            .map(|s| (s.t, (s.q[j] - lo) / (hi - lo)))
            .collect();
        for &(_, v) in &pts {
            let margin = v.min(1.0 - v);
            if margin < closest.0 {
                closest = (margin, name);
            }
        }
        jseries.push(Series {
            name: name.to_string(),
            points: pts,
            reference: false,
        });
    }
    line_plot(
        &out.join("joints.png"),
        "Joint positions against their limits (0 = lower, 1 = upper)",
        "time [s]",
        "normalised position",
        &jseries,
        (1000, 650),
    )?;
    fig(
        figures,
        "Joint positions against limits",
        "joints.png",
        &if closest.0.is_finite() {
            format!(
                "Measured, from the grasp on. Closest approach to a limit: {:.1} % of the range ({}).",
                closest.0 * 100.0,
                closest.1
            )
        } else {
            "No joint samples.".into()
        },
    );

    // Tracking error, from the grasp on (`held`): in Init a 0.5 m "hands relative" spike would
    // flatten the millimetres that matter.
    let pe: Vec<(f64, f64)> = held.iter().map(|s| (s.t, s.pos_err * 1e3)).collect();
    let oe: Vec<(f64, f64)> = held.iter().map(|s| (s.t, s.ori_err.to_degrees())).collect();
    let re: Vec<(f64, f64)> = held.iter().map(|s| (s.t, s.rel_err * 1e3)).collect();
    line_plot(
        &out.join("tracking.png"),
        "Pin tracking error",
        "time [s]",
        "mm / deg",
        &[
            Series {
                name: "pin position [mm]".into(),
                points: pe,
                reference: false,
            },
            Series {
                name: "pin orientation [deg]".into(),
                points: oe,
                reference: false,
            },
            Series {
                name: "hands relative [mm]".into(),
                points: re,
                reference: false,
            },
        ],
        size,
    )?;
    fig(figures, "Tracking error", "tracking.png",
        "Pin pose from the measured joints against the reference of the same cycle; the relative error is the grasp held between the hands. From the grasp on (not in Init, before it is captured).");

    // Loop jitter and compute time, from rt_control's own 100 ms windows.
    let st = &m.stats_history;
    let ser = |f: &dyn Fn(&ipc_schema::RtStats) -> f64, name: &str| Series {
        name: name.into(),
        points: st.iter().map(|(t, s)| (*t, f(s))).collect(),
        reference: false,
    };
    line_plot(
        &out.join("jitter.png"),
        "Wake-up jitter of the 1 kHz loop per 100 ms window",
        "time [s]",
        "us",
        &[
            ser(&|s| s.wakeup_jitter.p50_us, "p50"),
            ser(&|s| s.wakeup_jitter.p99_us, "p99"),
            ser(&|s| s.wakeup_jitter.max_us, "max"),
        ],
        size,
    )?;
    histogram(
        &out.join("jitter_hist.png"),
        "Worst wake-up jitter per window",
        "us",
        &st.iter()
            .map(|(_, s)| s.wakeup_jitter.max_us)
            .collect::<Vec<_>>(),
        40,
        size,
    )?;
    line_plot(
        &out.join("compute.png"),
        "Compute time of one cycle per 100 ms window",
        "time [s]",
        "us",
        &[
            ser(&|s| s.compute.p50_us, "p50"),
            ser(&|s| s.compute.p99_us, "p99"),
            ser(&|s| s.compute.max_us, "max"),
        ],
        size,
    )?;
    histogram(
        &out.join("compute_hist.png"),
        "Worst compute time per window",
        "us",
        &st.iter().map(|(_, s)| s.compute.max_us).collect::<Vec<_>>(),
        40,
        size,
    )?;
    fig(figures, "Loop wake-up jitter", "jitter.png", "Lateness of each wake-up against the absolute 1 ms schedule (clock_nanosleep TIMER_ABSTIME).");
    fig(
        figures,
        "Loop jitter histogram",
        "jitter_hist.png",
        "Distribution of the per-window worst case.",
    );
    fig(
        figures,
        "Cycle compute time",
        "compute.png",
        "Poll drives, CLIK step, safety, write setpoints, publish RobotState.",
    );
    fig(
        figures,
        "Compute time histogram",
        "compute_hist.png",
        "Distribution of the per-window worst case.",
    );

    // Latency from camera frame to DoughState (perception work plus two IPC hops).
    histogram(
        &out.join("perception_latency.png"),
        "Camera frame to DoughState latency",
        "us",
        &m.perception_latency_us,
        40,
        size,
    )?;
    fig(figures, "Perception latency", "perception_latency.png",
        "Frame timestamp to DoughState publication: iceoryx2 delivery of the 6 MB frame plus the OpenCV pipeline. `rodyman bench ipc` measures the IPC part alone.");
    Ok(())
}

/// The samples in which rt_control's tracking errors are measured against a reference: from
/// the first in Holding (the drives enabled and the grasp captured; Init ends there) on, in
/// Holding, Tracking, Stopping or Fault. A fault raised in Init, Disabled and unknown mode codes
/// are left out.
fn tracked_samples(history: &[super::monitor::RobotSample]) -> Vec<&super::monitor::RobotSample> {
    use ipc_schema::RtMode;
    history
        .iter()
        .skip_while(|s| RtMode::try_from(s.mode) != Ok(RtMode::Holding))
        .filter(|s| {
            matches!(
                RtMode::try_from(s.mode),
                Ok(RtMode::Holding | RtMode::Tracking | RtMode::Stopping | RtMode::Fault)
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::{final_decision, tracked_samples};
    use crate::demo::monitor::RobotSample;
    use ipc_schema::RtMode;
    use planner::process::FinalDecisionLog;
    use planner::search::{Excluded, ScoreTable};

    #[test]
    fn tracking_errors_are_drawn_from_the_grasp_on() {
        let modes = [
            RtMode::Init,
            RtMode::Fault, // raised in Init: no grasp yet
            RtMode::Init,
            RtMode::Holding,
            RtMode::Tracking,
            RtMode::Stopping,
            RtMode::Fault,
            RtMode::Disabled,
        ];
        let mut history: Vec<RobotSample> = modes
            .iter()
            .enumerate()
            .map(|(k, m)| RobotSample {
                t: k as f64,
                q: [0.0; ipc_schema::ROBOT_JOINTS],
                pin: [0.0; 3],
                pin_q: [0.0, 0.0, 0.0, 1.0],
                pin_ref: [0.0; 3],
                pos_err: 0.0,
                ori_err: 0.0,
                rel_err: 0.0,
                mode: m.code(),
                phase: 0,
            })
            .collect();
        history.push(RobotSample {
            mode: 99,
            ..history[4]
        });
        let t: Vec<f64> = tracked_samples(&history).iter().map(|s| s.t).collect();
        assert_eq!(t, [3.0, 4.0, 5.0, 6.0]);
        assert!(tracked_samples(&history[..3]).is_empty(), "never held");
    }

    #[test]
    fn the_decision_that_ended_a_run_is_drawn_and_a_bad_log_of_it_is_named() {
        let dir = tempfile::tempdir().unwrap();
        assert!(final_decision(dir.path()).unwrap().is_none());
        let log = FinalDecisionLog {
            after_actions: 2,
            replans: 1,
            reason: "no action improves the predicted cost".into(),
            table: ScoreTable {
                heights_m: vec![0.012, 0.014],
                angles_deg: vec![0.0, 90.0],
                theta: 0.3,
                cost_before: 0.103,
                cost: vec![vec![Some(0.2), None], vec![Some(0.25), Some(0.3)]],
                excluded: Excluded::default(),
            },
        };
        let json = dir.path().join("final_decision.json");
        std::fs::write(&json, serde_json::to_string(&log).unwrap()).unwrap();
        assert_eq!(final_decision(dir.path()).unwrap(), Some(log));
        let png = std::fs::read(dir.path().join("final_decision.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        std::fs::write(&json, "{\"after_actions\": 2").unwrap();
        let e = format!("{:#}", final_decision(dir.path()).unwrap_err());
        assert!(
            e.contains("final_decision.json") && e.contains("unreadable"),
            "{e}"
        );
    }
}
