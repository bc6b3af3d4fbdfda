//! Path feeder of the HIL tracking test (`tests/tests/hil_tracking.rs`, issue 3): stands in for
//! the planner process in front of a real `rt_control`.
//!
//! `path_feeder --map FILE --service-prefix P [--height-mm 12] [--angle-deg 0]
//! [--lookahead-ms 500] [--transient-ms 200] [--settle-ms 500] [--wait-s 180] [--trace FILE]`
//!
//! 1. Waits for rt_control's RobotState on `P` + `rodyman/rt/robot_state` to report Holding,
//!    lets it settle, then sends RtCommand Track (harmless when tracking is already allowed).
//! 2. Plans one action with `planner::pinpath::plan` on the map's default dough (the ball of
//!    `dough.volume`), starting from the measured pin pose (the ready pose when the robot is
//!    there), and streams its ToolPath chunks as the planner process does: chunk k is sent once
//!    `k * 250 <= consumed + look-ahead`, with `consumed` read from RobotState.
//! 3. Records every RobotState it receives (pin position and orientation error against the
//!    reference of the cycle, hands' error against the grasp, mode, phase, fault) until the
//!    path is consumed and rt_control is Holding again (or a fault, or a time-out), plus a short
//!    tail, and prints a JSON summary on stdout (figures for the transient, after it, the
//!    primitive and the connecting moves; faults; final mode; the commanded joint ranges).
//!    `--trace` writes one CSV line per state received, from the start. RobotState is polled
//!    every 0.4 periods (a reader keeps 2 samples), so nearly every cycle is seen.
//!
//! Exit code 0 when the summary was printed, whatever it says (the test judges it); 1 on errors
//! (no rt_control, IPC failure).

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use ipc_schema::ports::{self, Subscriber};
use ipc_schema::{
    monotonic_ns, service, PathPhase, RobotState, RtCommand, RtCommandKind, RtMode, ToolPath,
    ROBOT_JOINTS, SCHEMA_VERSION, TOOL_PATH_CHUNK,
};
use planner::pinpath::{self, PinPathParams};
use planner::state::Action;
use serde_json::{json, Value};

struct Args {
    map: Option<String>,
    prefix: String,
    height_mm: f64,
    angle_deg: f64,
    lookahead_ms: f64,
    transient_ms: f64,
    settle_ms: f64,
    tail_ms: f64,
    wait_s: f64,
    trace: Option<String>,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        map: None,
        prefix: String::new(),
        height_mm: 12.0,
        angle_deg: 0.0,
        lookahead_ms: 500.0,
        transient_ms: 200.0,
        settle_ms: 500.0,
        tail_ms: 300.0,
        wait_s: 180.0,
        trace: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().with_context(|| format!("{flag} needs a value"));
        let num = |v: String, flag: &str| -> Result<f64> {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .with_context(|| format!("{flag}: not a number: {v}"))
        };
        match flag.as_str() {
            "--map" => a.map = Some(value()?),
            "--service-prefix" => a.prefix = value()?,
            "--height-mm" => a.height_mm = num(value()?, &flag)?,
            "--angle-deg" => a.angle_deg = num(value()?, &flag)?,
            "--lookahead-ms" => a.lookahead_ms = num(value()?, &flag)?,
            "--transient-ms" => a.transient_ms = num(value()?, &flag)?,
            "--settle-ms" => a.settle_ms = num(value()?, &flag)?,
            "--tail-ms" => a.tail_ms = num(value()?, &flag)?,
            "--wait-s" => a.wait_s = num(value()?, &flag)?,
            "--trace" => a.trace = Some(value()?),
            "-h" | "--help" => {
                println!(
                    "path_feeder --map FILE --service-prefix P [--height-mm 12] [--angle-deg 0] \
                     [--lookahead-ms 500] [--transient-ms 200] [--settle-ms 500] [--tail-ms 300] \
                     [--wait-s 180] [--trace FILE]"
                );
                std::process::exit(0);
            }
            other => bail!("unknown argument {other}"),
        }
    }
    Ok(a)
}

/// One received RobotState, the fields the summary needs.
#[derive(Debug, Clone, Copy)]
struct Rec {
    cycle: u64,
    mode: u32,
    phase: u32,
    path_id: u64,
    index: u64,
    buffered: u32,
    pos_err: f64,
    ori_err: f64,
    hands_err: f64,
    fault: u32,
    fault_index: u32,
    feedback_lag: u32,
    q_cmd: [f64; ROBOT_JOINTS],
}

impl Rec {
    fn of(s: &RobotState) -> Self {
        Rec {
            cycle: s.cycle,
            mode: s.mode,
            phase: s.phase,
            path_id: s.path_id,
            index: s.tool_path_index,
            buffered: s.tool_path_buffered,
            pos_err: s.pin_position_error,
            ori_err: s.pin_orientation_error,
            hands_err: s.hands_relative_error,
            fault: s.fault,
            fault_index: s.fault_index,
            feedback_lag: s.feedback_lag,
            q_cmd: s.q_cmd,
        }
    }
}

fn mode_name(code: u32) -> String {
    match RtMode::try_from(code) {
        Ok(m) => format!("{m:?}"),
        Err(e) => e.to_string(),
    }
}

/// max, p99, p50 and count of `v` (null when empty).
fn stats(mut v: Vec<f64>) -> Value {
    if v.is_empty() {
        return json!({"n": 0, "max": null, "p99": null, "p50": null});
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    json!({"n": v.len(), "max": v[v.len() - 1], "p99": at(0.99), "p50": at(0.5)})
}

/// Every RobotState that arrived since the last call, oldest first.
fn drain(sub: &Subscriber<RobotState>, out: &mut Vec<RobotState>) -> Result<()> {
    while let Some(s) = sub.receive().map_err(ports::IpcError::Receive)? {
        out.push(*s.payload());
    }
    Ok(())
}

/// One CSV line of `--trace` (the header is written in `run`).
fn trace_line(f: &mut impl Write, s: &RobotState) -> Result<()> {
    let (worst, err) = (0..ROBOT_JOINTS)
        .map(|j| (j, (s.q[j] - s.q_cmd[j]).abs()))
        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
    writeln!(
        f,
        "{},{},{},{},{},{},{},{:.9},{:.9},{:.9},{},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
        s.timestamp_ns,
        s.cycle,
        s.mode,
        s.phase,
        s.path_id,
        s.tool_path_index,
        s.tool_path_buffered,
        s.pin_position_error,
        s.pin_orientation_error,
        s.hands_relative_error,
        s.fault,
        s.fault_index,
        worst,
        err,
        s.q[16],
        s.q_cmd[16],
        s.dq[16],
        s.q[17],
        s.q_cmd[17],
        s.dq[17],
        s.feedback_lag
    )?;
    Ok(())
}

fn main() {
    match run() {
        Ok(summary) => {
            println!("{}", serde_json::to_string_pretty(&summary).unwrap());
        }
        Err(e) => {
            eprintln!("path_feeder: {e:#}");
            std::process::exit(1);
        }
    }
}

fn run() -> Result<Value> {
    let a = parse_args()?;
    let map = match &a.map {
        Some(p) => HardwareMap::load(std::path::Path::new(p))
            .with_context(|| format!("hardware map {p}"))?,
        None => HardwareMap::default_map(),
    };
    let dt = map.period();
    let name = |s: &str| format!("{}{s}", a.prefix);
    let node = ports::open_node("path_feeder")?;
    let robot: Subscriber<RobotState> = ports::subscriber(&node, &name(service::ROBOT_STATE))?;
    let path_pub = ports::publisher::<ToolPath>(&node, &name(service::TOOL_PATH))?;
    let command = ports::publisher::<RtCommand>(&node, &name(service::RT_COMMAND))?;
    let mut inbox = Vec::with_capacity(8);
    // RobotState keeps 2 samples per reader: polling at 0.4 periods sees every cycle without
    // loading the (emulated) CPU more than needed.
    let poll = Duration::from_secs_f64(dt * 0.4);
    let mut trace = match &a.trace {
        Some(p) => {
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(p).with_context(|| format!("--trace {p}"))?,
            );
            writeln!(
                f,
                "t_ns,cycle,mode,phase,path_id,index,buffered,pos_err,ori_err,hands_err,fault,\
                 fault_index,worst_following_joint,worst_following_rad,neck1_q,neck1_q_cmd,\
                 neck1_dq,neck2_q,neck2_q_cmd,neck2_dq,feedback_lag"
            )?;
            Some(f)
        }
        None => None,
    };

    // 1. rt_control up and holding.
    let t0 = Instant::now();
    let mut holding_since: Option<Instant> = None;
    let mut last: Option<RobotState> = None;
    let mut modes_seen: Vec<String> = Vec::new();
    loop {
        inbox.clear();
        drain(&robot, &mut inbox)?;
        for s in &inbox {
            if let Some(f) = trace.as_mut() {
                trace_line(f, s)?;
            }
            let m = mode_name(s.mode);
            if modes_seen.last() != Some(&m) {
                eprintln!(
                    "path_feeder: rt_control {m} at cycle {} (fault {})",
                    s.cycle, s.fault
                );
                modes_seen.push(m);
            }
            if s.mode == RtMode::Holding.code() {
                holding_since.get_or_insert_with(Instant::now);
            } else {
                holding_since = None;
            }
            last = Some(*s);
        }
        if let Some(s) = &last {
            if s.mode == RtMode::Fault.code() || s.mode == RtMode::Disabled.code() {
                bail!(
                    "rt_control is {} (fault {} index {}) before any path",
                    mode_name(s.mode),
                    s.fault,
                    s.fault_index
                );
            }
        }
        if holding_since.is_some_and(|t| t.elapsed().as_secs_f64() * 1e3 >= a.settle_ms) {
            break;
        }
        if t0.elapsed().as_secs_f64() > a.wait_s {
            bail!(
                "rt_control not Holding within {} s on prefix `{}` (modes seen: {modes_seen:?})",
                a.wait_s,
                a.prefix
            );
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let start = last.expect("a RobotState");
    let waited_s = t0.elapsed().as_secs_f64();
    let mut cmd = ports::loan_default(&command)?;
    *cmd.payload_mut() = RtCommand {
        version: SCHEMA_VERSION,
        kind: RtCommandKind::Track.code(),
        timestamp_ns: monotonic_ns(),
    };
    cmd.send().map_err(ports::IpcError::Send)?;

    // 2. The path of one primitive action on the default ball, from where the pin is.
    let params = PinPathParams::from_map(&map);
    let dough = DoughShape::ball(map.dough.volume, map.dough.n_radii as usize);
    let action = Action {
        height: a.height_mm * 1e-3,
        angle: a.angle_deg.to_radians(),
    };
    let plate = map.plate_in_base();
    let m = start.pin_measured;
    let from = pinpath::waypoint_in_plate(&plate, m.position, m.orientation_xyzw);
    let yaw = from.1;
    let ready = params.ready;
    let start_offset = ((from.0[0] - ready[0]).powi(2)
        + (from.0[1] - ready[1]).powi(2)
        + (from.0[2] - ready[2]).powi(2))
    .sqrt();
    let path = pinpath::plan(
        &params,
        &dough,
        action,
        pinpath::axis_yaw(action.angle),
        Some(from),
    )
    .context("planning the path")?;
    let len = path.points.len() as u64;
    let primitive_samples = path
        .points
        .iter()
        .filter(|p| p.phase == PathPhase::Primitive)
        .count();
    eprintln!(
        "path_feeder: pin at {:.1} mm from the ready pose, yaw {:.2} deg in D; path of {} samples \
         ({:.2} s, {} in the primitive), {} chunks",
        start_offset * 1e3,
        yaw.to_degrees(),
        len,
        path.duration(),
        primitive_samples,
        path.n_chunks()
    );
    let path_id: u64 = 1;
    let lookahead = (a.lookahead_ms * 1e-3 / dt).round() as u64;
    let transient = (a.transient_ms * 1e-3 / dt).round() as u64;

    // 3. Stream and record.
    let mut sent = 0usize;
    let mut consumed = 0u64;
    let mut recs: Vec<Rec> = Vec::with_capacity(len as usize * 2 + 1000);
    let t_path = Instant::now();
    // Generous: the path's duration at a quarter of real time, plus a minute.
    let give_up = Duration::from_secs_f64(path.duration() * 4.0 + 60.0);
    let mut end: Option<(Instant, &'static str)> = None;
    let mut min_buffer_ahead: Option<i64> = None;
    loop {
        inbox.clear();
        drain(&robot, &mut inbox)?;
        for s in &inbox {
            let r = Rec::of(s);
            if let Some(f) = trace.as_mut() {
                trace_line(f, s)?;
            }
            if r.path_id == path_id {
                consumed = r.index;
                // How far ahead the ring was while more of the path was still to come.
                if r.mode == RtMode::Tracking.code() && r.index + u64::from(r.buffered) < len {
                    let ahead = i64::from(r.buffered);
                    min_buffer_ahead = Some(min_buffer_ahead.map_or(ahead, |m| m.min(ahead)));
                }
            }
            recs.push(r);
            if end.is_none() {
                if r.fault != 0 {
                    end = Some((Instant::now(), "fault"));
                } else if r.path_id == path_id && r.index >= len && r.mode == RtMode::Holding.code()
                {
                    end = Some((Instant::now(), "path done"));
                }
            }
        }
        while sent < path.n_chunks() && (sent * TOOL_PATH_CHUNK) as u64 <= consumed + lookahead {
            let mut chunk = ports::loan_default(&path_pub)?;
            path.fill_chunk(sent, path_id, 0, chunk.payload_mut());
            chunk.send().map_err(ports::IpcError::Send)?;
            sent += 1;
        }
        if let Some((t, _)) = end {
            if t.elapsed().as_secs_f64() * 1e3 >= a.tail_ms {
                break;
            }
        }
        if end.is_none() && t_path.elapsed() > give_up {
            end = Some((Instant::now(), "time-out"));
        }
        std::thread::sleep(poll);
    }
    if let Some(mut f) = trace {
        f.flush()?;
    }
    let ended = end.map(|e| e.1).unwrap_or("?");

    // Summary. Tracked cycles: the path's, in Tracking; after the transient: index past
    // `transient` samples from the path start.
    let ours = |r: &&Rec| r.path_id == path_id && r.mode == RtMode::Tracking.code();
    let tracked: Vec<&Rec> = recs.iter().filter(ours).collect();
    let after: Vec<&Rec> = tracked
        .iter()
        .copied()
        .filter(|r| r.index > transient)
        .collect();
    let primitive: Vec<&Rec> = after
        .iter()
        .copied()
        .filter(|r| r.phase == PathPhase::Primitive.code())
        .collect();
    let connecting: Vec<&Rec> = after
        .iter()
        .copied()
        .filter(|r| r.phase != PathPhase::Primitive.code())
        .collect();
    // All cycles, and the cycles whose feedback answered the last SYNC: a TPDO that comes a
    // SYNC late (a descheduled emulator in the VM) reports where the joints were a period
    // earlier, an error of the measurement's age rather than of the motion.
    let figures = |rs: &[&Rec]| {
        let fresh: Vec<&Rec> = rs.iter().copied().filter(|r| r.feedback_lag == 0).collect();
        let of = |rs: &[&Rec]| {
            json!({
                "pin_position_error_m": stats(rs.iter().map(|r| r.pos_err).collect()),
                "pin_orientation_error_rad": stats(rs.iter().map(|r| r.ori_err).collect()),
                "hands_relative_error_m": stats(rs.iter().map(|r| r.hands_err).collect()),
            })
        };
        let mut v = of(rs);
        v["fresh"] = of(&fresh);
        v["fresh_share"] = json!(if rs.is_empty() {
            0.0
        } else {
            fresh.len() as f64 / rs.len() as f64
        });
        v["feedback_lag_max"] = json!(rs.iter().map(|r| r.feedback_lag).max().unwrap_or(0));
        v
    };
    let transient_recs: Vec<&Rec> = tracked
        .iter()
        .copied()
        .filter(|r| r.index <= transient)
        .collect();
    // Cycles not seen by this reader while the path ran (RobotState is latest-wins, buffer 2).
    let mut not_seen = 0u64;
    for w in tracked.windows(2) {
        not_seen += w[1].cycle.saturating_sub(w[0].cycle + 1);
    }
    let mut faults: Vec<Value> = Vec::new();
    for r in &recs {
        if r.fault != 0
            && faults
                .last()
                .is_none_or(|f: &Value| f["code"] != r.fault || f["index"] != r.fault_index)
        {
            faults.push(json!({"code": r.fault, "index": r.fault_index, "cycle": r.cycle}));
        }
    }
    // What rt_control commanded to each drive while tracking (the bus peer checks the RPDOs).
    let mut q_min = [f64::INFINITY; ROBOT_JOINTS];
    let mut q_max = [f64::NEG_INFINITY; ROBOT_JOINTS];
    for r in &tracked {
        for j in 0..ROBOT_JOINTS {
            q_min[j] = q_min[j].min(r.q_cmd[j]);
            q_max[j] = q_max[j].max(r.q_cmd[j]);
        }
    }
    let q_cmd_range: Vec<Value> = (0..ROBOT_JOINTS)
        .map(|j| {
            if tracked.is_empty() {
                Value::Null
            } else {
                json!([q_min[j], q_max[j]])
            }
        })
        .collect();
    let last = recs.last().copied();
    let tracking_cycles = tracked.len();
    let first_tracking = tracked.first().map(|r| r.cycle);
    let last_tracking = tracked.last().map(|r| r.cycle);
    Ok(json!({
        "service_prefix": a.prefix,
        "period_s": dt,
        "waited_for_holding_s": waited_s,
        "action": {"height_m": action.height, "angle_deg": a.angle_deg},
        "path": {
            "samples": len,
            "duration_s": path.duration(),
            "primitive_samples": primitive_samples,
            "chunks": path.n_chunks(),
            "start_offset_from_ready_m": start_offset,
            "start_yaw_deg": yaw.to_degrees(),
        },
        "lookahead_samples": lookahead,
        "transient_samples": transient,
        "chunks_sent": sent,
        "min_buffered_while_tracking": min_buffer_ahead,
        "ended": ended,
        "states_received": recs.len(),
        "tracking_states": tracking_cycles,
        "tracking_cycles_span": match (first_tracking, last_tracking) {
            (Some(a), Some(b)) => json!(b - a + 1),
            _ => Value::Null,
        },
        "tracking_cycles_not_seen": not_seen,
        "consumed": consumed,
        "completed": consumed >= len,
        "transient": figures(&transient_recs),
        "after_transient": figures(&after),
        "primitive": figures(&primitive),
        "connecting": figures(&connecting),
        "final_mode": last.map(|r| mode_name(r.mode)),
        "final_fault": last.map(|r| r.fault),
        "final_hands_relative_error_m": last.map(|r| r.hands_err),
        "final_pin_position_error_m": last.map(|r| r.pos_err),
        "faults": faults,
        "q_cmd_range_rad": q_cmd_range,
    }))
}
