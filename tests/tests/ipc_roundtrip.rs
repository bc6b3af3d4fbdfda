//! Every payload of `ipc_schema` crosses a process boundary through iceoryx2 and comes back with
//! every field intact.
//!
//! This process fills each payload with seeded values in shared memory and publishes it on
//! `PREFIX/in/<name>`; the `ipc_peer echo` process (a second process, not a thread) checks the
//! schema version, copies the sample into a new loan, stamps its own receive time into
//! `timestamp_ns` and publishes it on `PREFIX/out/<name>`. Here every field is compared with what
//! was sent; the timestamp must lie between the send and the return (one CLOCK_MONOTONIC across
//! processes). At the end no service of the test is left in the system.

mod ipc_common;

use std::fmt::Debug;

use ipc_common::{prefix, wait_for, Peer, Rng};
use ipc_schema::ports::{self, IpcNode, Message, Publisher, Subscriber};
use ipc_schema::*;

const ROUNDS: usize = 3;

struct Lane<T: Message> {
    name: &'static str,
    out: Publisher<T>,
    back: Subscriber<T>,
}

impl<T: Message> Lane<T> {
    fn open(node: &IpcNode, prefix: &str, name: &'static str) -> Self {
        Lane {
            name,
            out: ports::publisher::<T>(node, &format!("{prefix}/in/{name}")).unwrap(),
            back: ports::subscriber::<T>(node, &format!("{prefix}/out/{name}")).unwrap(),
        }
    }

    /// Sends one sample filled by `fill` (timestamp set last) and returns the echo.
    fn send(&self, fill: impl FnOnce(&mut T), set_ts: fn(&mut T, u64)) -> u64 {
        let mut sample = ports::loan_default(&self.out).unwrap();
        fill(sample.payload_mut());
        let sent_at = monotonic_ns();
        set_ts(sample.payload_mut(), sent_at);
        sample.send().unwrap();
        sent_at
    }

    fn receive(&self) -> ports::Received<T> {
        wait_for(&format!("the echo of {}", self.name), || {
            self.back.receive().unwrap()
        })
    }
}

/// Sends `expected` (as filled by `fill`), receives the echo, checks the peer's timestamp and
/// then every other field.
fn round_trip<T: Message + Copy + PartialEq + Debug>(
    lane: &Lane<T>,
    fill: impl Fn(&mut T),
    ts: fn(&T) -> u64,
    set_ts: fn(&mut T, u64),
) -> T {
    let sent_at = lane.send(&fill, set_ts);
    let got = lane.receive();
    let returned_at = monotonic_ns();
    let echoed = *got.payload();
    let peer_ts = ts(&echoed);
    assert!(
        sent_at <= peer_ts && peer_ts <= returned_at,
        "{}: the peer's receive time {peer_ts} is outside [{sent_at}, {returned_at}]",
        lane.name
    );
    let mut expected = echoed;
    // Rebuild what was sent, in a zeroed value like the loan, then take the peer's timestamp.
    // SAFETY: every payload is plain data for which all-zero bytes are a valid value (integers,
    // floats and arrays of them; enums travel as u32 codes), exactly what `loan_default` writes.
    unsafe { std::ptr::write_bytes(&mut expected as *mut T, 0, 1) };
    expected.stamp_version();
    fill(&mut expected);
    set_ts(&mut expected, peer_ts);
    assert_eq!(
        echoed, expected,
        "{}: a field changed on the way",
        lane.name
    );
    echoed
}

fn fill_pose(r: &mut Rng, p: &mut Pose) {
    r.fill_f64(&mut p.position);
    r.fill_f64(&mut p.orientation_xyzw);
}

fn frame_pattern(seed: u64, frame: &mut RgbdFrame) {
    let mut r = Rng(seed);
    frame.width = MAX_IMAGE_WIDTH as u32;
    frame.height = MAX_IMAGE_HEIGHT as u32;
    frame.has_depth = 1;
    frame.seq = r.u64();
    r.fill_f64(&mut frame.intrinsics);
    frame.rgb.iter_mut().for_each(|b| *b = r.u8());
    frame.depth_mm.iter_mut().for_each(|d| *d = r.u32() as u16);
}

fn first_difference<T: PartialEq>(a: &[T], b: &[T]) -> Option<usize> {
    a.iter().zip(b).position(|(x, y)| x != y)
}

#[test]
fn every_payload_crosses_to_another_process_and_back_with_every_field_intact() {
    let prefix = prefix("roundtrip");
    let node = ports::open_node("ipc_roundtrip_test").unwrap();
    let frame = Lane::<RgbdFrame>::open(&node, &prefix, "rgbd_frame");
    let dough = Lane::<DoughState>::open(&node, &prefix, "dough_state");
    let path = Lane::<ToolPath>::open(&node, &prefix, "tool_path");
    let plan = Lane::<PlanStatus>::open(&node, &prefix, "plan_status");
    let state = Lane::<RobotState>::open(&node, &prefix, "robot_state");
    let stats = Lane::<RtStats>::open(&node, &prefix, "rt_stats");
    let fault = Lane::<FaultReport>::open(&node, &prefix, "fault");
    let estop = Lane::<EStop>::open(&node, &prefix, "estop");
    let command = Lane::<RtCommand>::open(&node, &prefix, "rt_command");
    let can = Lane::<CanFrameMsg>::open(&node, &prefix, "canbus");

    let peer = Peer::start(&["echo", &prefix, &ROUNDS.to_string()]);
    let codes = |all: &[u32]| all.to_vec();
    let perception = codes(
        &PerceptionStatus::ALL
            .iter()
            .map(|s| s.code())
            .collect::<Vec<_>>(),
    );
    let phases: Vec<u32> = PathPhase::ALL.iter().map(|s| s.code()).collect();
    let plan_phases: Vec<u32> = PlanPhase::ALL.iter().map(|s| s.code()).collect();
    let modes: Vec<u32> = RtMode::ALL.iter().map(|s| s.code()).collect();
    let faults: Vec<u32> = FaultCode::ALL.iter().map(|s| s.code()).collect();
    let kinds: Vec<u32> = RtCommandKind::ALL.iter().map(|s| s.code()).collect();

    for round in 0..ROUNDS as u64 {
        let seed = 1000 + round;

        // The 6.1 MB frame: written in place, checked against the regenerated pattern.
        let sent_at = frame.send(|f| frame_pattern(seed, f), |f, t| f.timestamp_ns = t);
        let got = frame.receive();
        let got = got.payload();
        assert_eq!(got.version, SCHEMA_VERSION);
        assert!(got.timestamp_ns >= sent_at && got.timestamp_ns <= monotonic_ns());
        let mut want = ports::loan_default(&frame.out).unwrap();
        frame_pattern(seed, want.payload_mut());
        let want = want.payload();
        assert_eq!(
            (got.width, got.height, got.has_depth, got.seq),
            (want.width, want.height, want.has_depth, want.seq)
        );
        assert_eq!(got.intrinsics, want.intrinsics);
        assert_eq!(
            first_difference(&got.rgb, &want.rgb),
            None,
            "rgb byte differs"
        );
        assert_eq!(
            first_difference(&got.depth_mm, &want.depth_mm),
            None,
            "depth pixel differs"
        );

        let d = round_trip(
            &dough,
            |d: &mut DoughState| {
                let mut r = Rng(seed + 1);
                d.status = r.pick(&perception);
                d.seq = r.u64();
                d.frame_timestamp_ns = r.u64();
                d.n_radii = 36;
                d.markers_used = 4;
                r.fill_f64(&mut d.radii);
                r.fill_f64(&mut d.center);
                d.theta = r.f64();
                d.thickness = r.f64();
                d.area = r.f64();
                d.reprojection_error_px = r.f64();
                d.mask_area_px = r.f64();
                d.convexity = r.f64();
                d.fragment_area = r.f64();
                d.fragments = r.u64();
            },
            |d| d.timestamp_ns,
            |d, t| d.timestamp_ns = t,
        );
        assert!(PerceptionStatus::try_from(d.status).is_ok());

        let p = round_trip(
            &path,
            |p: &mut ToolPath| {
                let mut r = Rng(seed + 2);
                p.n_samples = TOOL_PATH_CHUNK as u32;
                p.path_id = r.u64();
                p.first_index = r.u64();
                p.path_len = r.u64();
                p.action_index = r.u32();
                for (ph, s) in p.phase.iter_mut().zip(p.samples.iter_mut()) {
                    *ph = r.pick(&phases);
                    fill_pose(&mut r, &mut s.pose);
                    r.fill_f64(&mut s.linear_velocity);
                    r.fill_f64(&mut s.angular_velocity);
                }
            },
            |p| p.timestamp_ns,
            |p, t| p.timestamp_ns = t,
        );
        assert!(p.phase.iter().all(|&c| PathPhase::try_from(c).is_ok()));

        let s = round_trip(
            &plan,
            |s: &mut PlanStatus| {
                let mut r = Rng(seed + 3);
                s.phase = r.pick(&plan_phases);
                s.actions_done = r.u32();
                s.actions_planned = r.u32();
                s.replans = r.u32();
                s.cost = r.f64();
                s.iou = r.f64();
                s.action_height = r.f64();
                s.action_angle = r.f64();
                s.predicted_cost = r.f64();
            },
            |s| s.timestamp_ns,
            |s, t| s.timestamp_ns = t,
        );
        assert!(PlanPhase::try_from(s.phase).is_ok());

        let rs = round_trip(
            &state,
            |s: &mut RobotState| {
                let mut r = Rng(seed + 4);
                s.mode = r.pick(&modes);
                s.cycle = r.u64();
                r.fill_f64(&mut s.q);
                r.fill_f64(&mut s.dq);
                r.fill_f64(&mut s.q_cmd);
                fill_pose(&mut r, &mut s.pin_measured);
                fill_pose(&mut r, &mut s.pin_reference);
                s.pin_position_error = r.f64();
                s.pin_orientation_error = r.f64();
                s.hands_relative_error = r.f64();
                s.path_id = r.u64();
                s.tool_path_index = r.u64();
                s.tool_path_buffered = r.u32();
                s.phase = r.pick(&phases);
                s.fault = r.pick(&faults);
                s.fault_index = r.u32();
            },
            |s| s.timestamp_ns,
            |s, t| s.timestamp_ns = t,
        );
        assert!(RtMode::try_from(rs.mode).is_ok() && FaultCode::try_from(rs.fault).is_ok());

        round_trip(
            &stats,
            |s: &mut RtStats| {
                let mut r = Rng(seed + 5);
                s.realtime = 1;
                s.cycles = r.u64();
                s.wakeup_jitter = Percentiles {
                    p50_us: r.f64(),
                    p99_us: r.f64(),
                    max_us: r.f64(),
                };
                s.compute = Percentiles {
                    p50_us: r.f64(),
                    p99_us: r.f64(),
                    max_us: r.f64(),
                };
                s.overruns = r.u64();
                s.max_consecutive_overruns = r.u64();
                s.faults = r.u64();
                s.log_dropped = r.u64();
            },
            |s| s.timestamp_ns,
            |s, t| s.timestamp_ns = t,
        );

        let f = round_trip(
            &fault,
            |f: &mut FaultReport| {
                let mut r = Rng(seed + 6);
                f.code = r.pick(&faults);
                f.index = r.u32();
                f.detail = r.u32();
                f.cycle = r.u64();
            },
            |f| f.timestamp_ns,
            |f, t| f.timestamp_ns = t,
        );
        assert!(FaultCode::try_from(f.code).is_ok());

        round_trip(
            &estop,
            |e: &mut EStop| {
                let mut r = Rng(seed + 7);
                e.reason = r.u32();
                e.source_pid = std::process::id();
            },
            |e| e.timestamp_ns,
            |e, t| e.timestamp_ns = t,
        );

        let c = round_trip(
            &command,
            |c: &mut RtCommand| c.kind = Rng(seed + 8).pick(&kinds),
            |c| c.timestamp_ns,
            |c, t| c.timestamp_ns = t,
        );
        assert!(RtCommandKind::try_from(c.kind).is_ok());

        round_trip(
            &can,
            |m: &mut CanFrameMsg| {
                let mut r = Rng(seed + 9);
                m.sender = r.u32();
                m.id = r.u32() & 0x1FFF_FFFF;
                m.extended = 1;
                m.fd = 1;
                m.len = CAN_MAX_DATA as u8;
                m.data.iter_mut().for_each(|b| *b = r.u8());
            },
            |m| m.timestamp_ns,
            |m, t| m.timestamp_ns = t,
        );
    }
    peer.finish();

    let names: Vec<String> = [
        "rgbd_frame",
        "dough_state",
        "tool_path",
        "plan_status",
        "robot_state",
        "rt_stats",
        "fault",
        "estop",
        "rt_command",
        "canbus",
    ]
    .iter()
    .flat_map(|n| [format!("{prefix}/in/{n}"), format!("{prefix}/out/{n}")])
    .collect();
    drop((
        frame, dough, path, plan, state, stats, fault, estop, command, can,
    ));
    for name in &names {
        assert!(
            !ports::service_exists(name).unwrap(),
            "service {name} left behind"
        );
    }
    drop(node);
}
