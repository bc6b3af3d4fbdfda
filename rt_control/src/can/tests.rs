//! In-process tests of the master against the emulator over [`MemoryBus`]: enabling, holding,
//! tracking (checked against the second-order model's frequency response), every injected fault,
//! quick stop and disable, malformed traffic.

use hw_config::map::HardwareMap;
use hw_config::model::JOINT_NAMES;

use super::cia402::Cia402State;
use super::emulator::{initial_posture, BusEmulator, DriveDynamics, InjectedFault};
use super::*;

struct Rig {
    master: DriveSet<MemoryEndpoint>,
    emulators: Vec<(MemoryEndpoint, BusEmulator)>,
    /// A third endpoint per bus for injecting foreign frames.
    peers: Vec<MemoryEndpoint>,
    cycle: u64,
    now_ns: u64,
}

impl Rig {
    fn new() -> Self {
        Self::with_map(&HardwareMap::default_map())
    }

    fn with_map(map: &HardwareMap) -> Self {
        Self::with_dynamics(map, DriveDynamics::default())
    }

    fn with_dynamics(map: &HardwareMap, dynamics: DriveDynamics) -> Self {
        let q0 = initial_posture(map);
        let mut masters = Vec::new();
        let mut emulators = Vec::new();
        let mut peers = Vec::new();
        for (i, b) in map.buses.iter().enumerate() {
            let bus = MemoryBus::with_capacity(&b.name, 3, 256);
            masters.push(bus.endpoint());
            emulators.push((
                bus.endpoint(),
                BusEmulator::from_map(map, i, &q0, dynamics).unwrap(),
            ));
            peers.push(bus.endpoint());
        }
        let mut master = DriveSet::new(map, masters).unwrap();
        master.start(0).unwrap();
        let mut rig = Rig {
            master,
            emulators,
            peers,
            cycle: 0,
            now_ns: 0,
        };
        rig.run_emulators();
        rig
    }

    fn run_emulators(&mut self) {
        for (ep, emu) in self.emulators.iter_mut() {
            let mut outbox: heapless::Vec<CanFrame, 512> = heapless::Vec::new();
            emu.tick(self.now_ns, &mut |f| {
                let _ = outbox.push(*f);
            });
            while let Some(f) = ep.recv().unwrap() {
                emu.on_frame(&f, &mut |f| {
                    let _ = outbox.push(*f);
                });
            }
            for f in &outbox {
                ep.send(f).unwrap();
            }
        }
        // The injection endpoints never read: drain them so their rings do not fill up.
        for p in self.peers.iter_mut() {
            while p.recv().unwrap().is_some() {}
        }
    }

    /// One control cycle: poll, optional enable step, write, emulators answer.
    fn cycle(&mut self, q_cmd: &[f64; JOINTS], enabling: bool) -> EnableProgress {
        self.cycle += 1;
        self.now_ns += 1_000_000;
        self.master.poll(self.cycle);
        let p = if enabling {
            self.master.enable_step(self.cycle)
        } else {
            EnableProgress::InProgress
        };
        self.master.write(q_cmd, self.cycle).unwrap();
        self.run_emulators();
        p
    }

    fn enable(&mut self) -> u64 {
        for _ in 0..200 {
            let q = self.master.positions();
            if self.cycle(&q, true) == EnableProgress::AllEnabled {
                return self.cycle;
            }
        }
        panic!("drives did not enable in 200 cycles");
    }

    fn emulated(&mut self, joint: usize) -> &mut super::emulator::EmulatedDrive {
        self.emulators
            .iter_mut()
            .find_map(|(_, e)| e.drive_for_joint_mut(joint))
            .expect("joint on some bus")
    }
}

#[test]
fn all_eighteen_drives_walk_the_state_machine_to_operation_enabled_and_hold_their_posture() {
    let mut rig = Rig::new();
    let enabled_at = rig.enable();
    // NMT start, boot (2 SYNCs), then shutdown, switch on, enable: a handful of cycles.
    assert!(enabled_at < 20, "enabled at cycle {enabled_at}");
    let q0 = initial_posture(&HardwareMap::default_map());
    for _ in 0..500 {
        let q = q0;
        rig.cycle(&q, false);
        assert_eq!(rig.master.check(rig.cycle), Ok(()));
    }
    for j in 0..JOINTS {
        let fb = rig.master.feedback()[j];
        assert_eq!(
            fb.state,
            Cia402State::OperationEnabled,
            "{}",
            JOINT_NAMES[j]
        );
        let truth = rig.emulated(j).position();
        // One encoder count of the 17-bit encoder through a 120:1 gear is 0.4 urad.
        assert!(
            (fb.position - truth).abs() < 1e-6,
            "{}: {} vs {truth}",
            JOINT_NAMES[j],
            fb.position
        );
        assert!((fb.position - q0[j].clamp(-10.0, 10.0)).abs() < 1e-4 || j >= 16);
        assert_eq!(fb.sync_lag, 0);
        assert_eq!(fb.nmt, codec::NmtState::Operational);
    }
    for s in rig.master.bus_stats() {
        assert_eq!(
            s.rx_malformed + s.rx_unknown_node + s.rx_bad_statusword + s.tx_errors,
            0,
            "{s:?}"
        );
    }
}

#[test]
fn counts_and_radians_convert_with_gear_sign_and_offset() {
    let mut map = HardwareMap::default_map();
    let d = map
        .drives
        .iter_mut()
        .find(|d| d.joint == "arm_left_3_joint")
        .unwrap();
    d.sign = -1;
    d.offset = 0.25;
    d.gear_ratio = 100.0;
    d.counts_per_rad = 4096.0 / (2.0 * std::f64::consts::PI);
    let rig = Rig::with_map(&map);
    let j = JOINT_NAMES
        .iter()
        .position(|n| *n == "arm_left_3_joint")
        .unwrap();
    // One joint revolution past the offset is 100 motor revolutions of 4096 counts, reversed.
    let q = 0.25 + 2.0 * std::f64::consts::PI;
    assert_eq!(rig.master.joint_to_counts(j, q), -409_600);
    assert_eq!(rig.master.joint_to_counts(j, 0.25), 0);
    for c in [-1_000_000, -1, 0, 7, 123_456] {
        let q = rig.master.counts_to_joint(j, c);
        assert_eq!(rig.master.joint_to_counts(j, q), c);
    }
}

#[test]
fn the_emulated_position_loop_matches_the_second_order_frequency_response() {
    // The bare loop (no feedforward), whose response is the plain second-order one, from well
    // below its bandwidth to at it: gain 0.998 at 2 Hz, 0.854 at 20 Hz and 1 / (2 zeta) = 0.556
    // at 40 Hz, with the phase lag going from 5 to 90 degrees. A drive that copied its target
    // (gain 1, no lag), or one with another damping, fails above a few hertz.
    let d = DriveDynamics {
        velocity_feedforward: 0.0,
        ..DriveDynamics::default()
    };
    for (f, amp) in [(2.0, 0.05), (10.0, 0.01), (20.0, 0.004), (40.0, 0.002)] {
        let (gain, lag, rig) = measured_response(d, f, amp, 3000);
        let r = f / d.bandwidth_hz;
        let theory = 1.0 / ((1.0 - r * r).powi(2) + (2.0 * d.damping * r).powi(2)).sqrt();
        // The continuous loop's lag, less half a period: the targets are a staircase held for
        // the period (a zero-order hold, dt / 2 behind the sine) and the position is read after
        // the cycle that integrated it (dt ahead of the target's time stamp).
        let dt = 1e-3;
        let theory_lag =
            (2.0 * d.damping * r).atan2(1.0 - r * r) - 2.0 * std::f64::consts::PI * f * dt / 2.0;
        // Measured 2026-12-24: gains within 0.4 %, lags within 1.5 degrees at 40 Hz (the
        // integrator's own discretisation, which grows with (w dt)^2).
        assert!(
            (gain - theory).abs() < 0.01 * theory,
            "{f} Hz: gain {gain} vs theory {theory}"
        );
        assert!(
            (lag - theory_lag).abs() < 2f64.to_radians(),
            "{f} Hz: lag {:.2} vs theory {:.2} degrees",
            lag.to_degrees(),
            theory_lag.to_degrees()
        );
        assert_eq!(rig.master.check(rig.cycle), Ok(()));
    }
}

/// Gain and phase lag (rad) of the emulated loop of torso_1_joint at `f` Hz, from the first
/// Fourier coefficients of its position over whole periods after the first second.
fn measured_response(dynamics: DriveDynamics, f: f64, amp: f64, steps: usize) -> (f64, f64, Rig) {
    let mut rig = Rig::with_dynamics(&HardwareMap::default_map(), dynamics);
    rig.enable();
    let j = 0;
    let base = rig.master.positions();
    let w = 2.0 * std::f64::consts::PI * f;
    let per = (1000.0 / f).round() as usize;
    let first = 1000;
    let last = first + ((steps - first) / per) * per;
    let (mut s, mut c) = (0.0, 0.0);
    for k in 0..last {
        let t = k as f64 * 1e-3;
        let mut q = base;
        q[j] = base[j] + amp * (w * t).sin();
        rig.cycle(&q, false);
        if k >= first {
            let y = rig.emulated(j).position() - base[j];
            s += y * (w * t).sin();
            c += y * (w * t).cos();
        }
    }
    let n = (last - first) as f64;
    let (a, b) = (2.0 * s / n, 2.0 * c / n);
    (a.hypot(b) / amp, (-b).atan2(a), rig)
}

#[test]
fn velocity_feedforward_gives_the_gain_of_its_transfer_function() {
    // With feedforward gain c the loop is (wn^2 + 2 zeta wn c s) / (s^2 + 2 zeta wn s + wn^2):
    // at 20 Hz against 40 Hz the bare loop (c = 0) attenuates to 0.854 and the full feedforward
    // (c = 1) overshoots to 1.148, so the two settings cannot be mistaken for each other.
    for c in [0.0, 1.0] {
        let d = DriveDynamics {
            velocity_feedforward: c,
            ..DriveDynamics::default()
        };
        let f = 20.0;
        let r = f / d.bandwidth_hz;
        let num = (1.0 + (2.0 * d.damping * c * r).powi(2)).sqrt();
        let den = ((1.0 - r * r).powi(2) + (2.0 * d.damping * r).powi(2)).sqrt();
        let theory = num / den;
        // 0.002 rad at 20 Hz stays far below the joint's velocity limit.
        let (measured, _, _) = measured_response(d, f, 0.002, 2000);
        assert!(
            (measured - theory).abs() < 0.015 * theory,
            "feedforward {c}: gain {measured} vs theory {theory}"
        );
    }
}

#[test]
fn with_feedforward_a_ramp_is_followed_without_the_bare_loops_lag() {
    // Ramp following error behind the last target: 2 zeta / wn * v for a continuous ramp (7.2 ms at
    // 40 Hz, 0.9), less half a period for the bare loop because its staircase of targets, each
    // held for the period, runs on average dt / 2 ahead of the ramp; none with feedforward,
    // where the target written before a SYNC is reached by the next one.
    let v = 0.4;
    for c in [0.0, 1.0] {
        let d = DriveDynamics {
            velocity_feedforward: c,
            ..DriveDynamics::default()
        };
        let mut rig = Rig::with_dynamics(&HardwareMap::default_map(), d);
        rig.enable();
        let j = 3;
        let mut q = rig.master.positions();
        for _ in 0..600 {
            q[j] += v * 1e-3;
            rig.cycle(&q, false);
        }
        let lag = q[j] - rig.emulated(j).position();
        let wn = 2.0 * std::f64::consts::PI * d.bandwidth_hz;
        let theory = (1.0 - c) * (2.0 * d.damping / wn - 0.5e-3) * v;
        assert!(
            (lag - theory).abs() < 0.02 * (2.0 * d.damping / wn * v),
            "feedforward {c}: lag {lag} rad vs theory {theory} rad"
        );
    }
}

#[test]
fn the_reported_velocity_is_the_drive_velocity_in_joint_units() {
    let mut rig = Rig::new();
    rig.enable();
    let j = 3;
    let mut q = rig.master.positions();
    for _ in 0..400 {
        q[j] += 0.0004; // 0.4 rad/s ramp
        rig.cycle(&q, false);
    }
    let v = rig.master.feedback()[j].velocity;
    let truth = rig.emulated(j).velocity();
    // The report is the drive's velocity to the 0.001 rad/s resolution of the TPDO; the drive
    // follows the 0.4 rad/s staircase of 1 ms targets to within 1 % at the sampling instant.
    assert!(
        (v - truth).abs() <= 0.0005 + 1e-12,
        "velocity {v}, drive {truth}"
    );
    assert!((v - 0.4).abs() < 0.004, "velocity {v}");
}

#[test]
fn a_drive_that_stops_answering_is_a_feedback_timeout_after_the_configured_cycles() {
    let mut rig = Rig::new();
    rig.enable();
    let j = JOINT_NAMES
        .iter()
        .position(|n| *n == "arm_left_3_joint")
        .unwrap();
    rig.emulated(j).inject(InjectedFault::Silent);
    let limit = rig.master.limits().feedback_timeout_cycles;
    let q = rig.master.positions();
    let mut detected = None;
    for k in 1..=limit + 5 {
        rig.cycle(&q, false);
        if let Err(f) = rig.master.check(rig.cycle) {
            detected = Some((k, f));
            break;
        }
    }
    let (k, f) = detected.expect("silence not detected");
    assert_eq!(f.joint, j);
    assert!(
        matches!(f.kind, DriveFaultKind::FeedbackTimeout { .. }),
        "{f:?}"
    );
    assert_eq!(f.code(), ipc_schema::FaultCode::FeedbackTimeout);
    // The TPDO answering the SYNC of the injection cycle was already on the bus, so the last
    // feedback is from cycle 1; the fault is raised in the first cycle past the limit after it.
    assert_eq!(k, limit + 2);
}

#[test]
fn late_feedback_during_enabling_holds_an_enabled_drive_instead_of_disabling_it() {
    // The HIL VM's master once woke 47 ms late while the last drives were still walking: an
    // enabled drive's feedback looked stale and the master sent it disable voltage. Now the
    // stale drive keeps its controlword; here it listens but does not answer (Silent) for
    // longer than the feedback timeout while the enable walk goes on, and must stay enabled.
    let mut rig = Rig::new();
    rig.enable();
    let j = JOINT_NAMES
        .iter()
        .position(|n| *n == "torso_1_joint")
        .unwrap();
    rig.emulated(j).inject(InjectedFault::Silent);
    let limit = rig.master.limits().feedback_timeout_cycles;
    let q = rig.master.positions();
    for k in 1..=limit + 10 {
        let progress = rig.cycle(&q, true);
        // Stale from the first cycle past the timeout (the TPDO of the injection cycle's SYNC
        // was already on the bus, as in the feedback-timeout test).
        if k >= limit + 2 {
            assert_eq!(
                progress,
                EnableProgress::InProgress,
                "cycle {k} of the silence"
            );
        }
        assert_eq!(
            rig.emulated(j).state(),
            Cia402State::OperationEnabled,
            "cycle {k} of the silence"
        );
    }
    rig.emulated(j).inject(InjectedFault::Heal);
    let mut enabled = false;
    for _ in 0..5 {
        if rig.cycle(&q, true) == EnableProgress::AllEnabled {
            enabled = true;
            break;
        }
        assert_eq!(rig.emulated(j).state(), Cia402State::OperationEnabled);
    }
    assert!(
        enabled,
        "no re-walk needed: enabled as soon as feedback is back"
    );
}

#[test]
fn a_drive_never_heard_from_is_kept_at_disable_voltage_and_fails_the_enable_by_timeout() {
    let mut rig = Rig::new();
    let j = 5;
    rig.emulated(j).inject(InjectedFault::Silent);
    let limit = rig.master.limits().enable_timeout_cycles;
    let mut outcome = EnableProgress::InProgress;
    for _ in 0..limit + 5 {
        let q = rig.master.positions();
        outcome = rig.cycle(&q, true);
        if outcome != EnableProgress::InProgress {
            break;
        }
    }
    assert_eq!(outcome, EnableProgress::Failed { joint: j });
    assert_ne!(rig.emulated(j).state(), Cia402State::OperationEnabled);
}

#[test]
fn an_emcy_is_a_drive_fault_with_its_code_and_a_fault_reset_recovers_the_drive() {
    let mut rig = Rig::new();
    rig.enable();
    let j = 10;
    rig.emulated(j).inject(InjectedFault::Emcy { code: 0x2310 });
    let q = rig.master.positions();
    rig.cycle(&q, false);
    rig.cycle(&q, false);
    let f = rig.master.check(rig.cycle).unwrap_err();
    assert_eq!(
        f,
        DriveFault {
            joint: j,
            kind: DriveFaultKind::Fault { emcy: Some(0x2310) }
        }
    );
    assert_eq!(f.detail(), 0x2310);
    assert_eq!(rig.master.feedback()[j].state, Cia402State::Fault);
    // Re-enabling resets the fault (rising edge of bit 7) and walks the drive back up.
    rig.enable();
    assert_eq!(rig.master.check(rig.cycle), Ok(()));
    assert!(!rig.master.feedback()[j].fault);
    assert_eq!(
        rig.master.feedback()[j].last_emcy,
        Some(0x2310),
        "kept for the report"
    );
}

#[test]
fn a_position_jump_is_detected_on_the_next_tpdo() {
    let mut rig = Rig::new();
    rig.enable();
    let j = 5;
    let q = rig.master.positions();
    rig.cycle(&q, false);
    rig.emulated(j)
        .inject(InjectedFault::PositionJump { rad: 0.05 });
    rig.cycle(&q, false);
    rig.cycle(&q, false);
    assert_eq!(
        rig.master.check(rig.cycle),
        Err(DriveFault {
            joint: j,
            kind: DriveFaultKind::PositionJump
        })
    );
    rig.master.clear_faults();
    // The drive's loop pulls the joint back smoothly: no new jump.
    for _ in 0..50 {
        rig.cycle(&q, false);
    }
    assert_eq!(rig.master.check(rig.cycle), Ok(()));
}

/// A rig with every drive enabled, its commands, and 90 % of joint `j`'s speed limit as a step
/// per 1 ms cycle.
fn enabled_rig_moving(j: usize) -> (Rig, [f64; JOINTS], f64) {
    let map = HardwareMap::default_map();
    let mut rig = Rig::with_map(&map);
    rig.enable();
    let vmax = map.drives_in_joint_order()[j].expect("drive").max_velocity;
    let q = rig.master.positions();
    (rig, q, 0.9 * vmax * 1e-3)
}

/// `n` cycles, joint `j` commanded `step` further in each.
fn advance(rig: &mut Rig, q: &mut [f64; JOINTS], j: usize, step: f64, n: usize) {
    for _ in 0..n {
        q[j] += step;
        rig.cycle(q, false);
    }
}

#[test]
fn motion_between_tpdos_is_judged_over_the_syncs_they_answer_not_their_arrivals() {
    // A joint at 90 % of its speed limit; its TPDOs come 3 SYNCs late, then not at all for 5
    // cycles, then the drive heals and its backlog and a fresh TPDO arrive in one cycle. The
    // last two frames arrive in the same cycle but answer SYNCs 8 apart: 8 cycles of motion,
    // more than the velocity limit allows over one cycle plus the tolerance.
    let j = 2;
    let (mut rig, mut q, step) = enabled_rig_moving(j);
    let run = |rig: &mut Rig, q: &mut [f64; JOINTS], n: usize| advance(rig, q, j, step, n);
    run(&mut rig, &mut q, 200);
    rig.emulated(j).inject(InjectedFault::LateTpdo { syncs: 3 });
    run(&mut rig, &mut q, 10);
    rig.emulated(j).inject(InjectedFault::Silent);
    run(&mut rig, &mut q, 5);
    rig.emulated(j).inject(InjectedFault::Heal);
    run(&mut rig, &mut q, 3);
    let fb = rig.master.feedback()[j];
    assert_eq!(fb.sync_lag, 0);
    assert!(
        (fb.position - q[j]).abs() < 50.0 * step,
        "the joint did not follow"
    );
    assert!(!fb.position_jump, "motion at 0.9 x the limit called a jump");
    assert_eq!(rig.master.check(rig.cycle), Ok(()));
    // The same gap with a 0.05 rad glitch on the fresh frame is still a jump.
    rig.emulated(j).inject(InjectedFault::LateTpdo { syncs: 3 });
    run(&mut rig, &mut q, 10);
    rig.emulated(j).inject(InjectedFault::Silent);
    run(&mut rig, &mut q, 5);
    rig.emulated(j)
        .inject(InjectedFault::PositionJump { rad: 0.05 });
    rig.emulated(j).inject(InjectedFault::Heal);
    run(&mut rig, &mut q, 3);
    assert!(rig.master.feedback()[j].position_jump);
}

#[test]
fn a_backlog_later_than_the_sync_echo_counts_is_chained_to_the_syncs_it_answers() {
    // The 3-bit echo reads a TPDO 10 SYNCs late as 2 late. A joint at 90 % of its speed limit
    // answers 10 SYNCs late, then says nothing for 8 cycles (its last 10 answers still queued,
    // the next 8 lost), then its backlog and a fresh frame arrive in one cycle: 9 SYNCs of
    // motion between the last two, which the echo alone puts 1 SYNC apart (a jump here).
    let j = 2;
    let (mut rig, mut q, step) = enabled_rig_moving(j);
    let run = |rig: &mut Rig, q: &mut [f64; JOINTS], n: usize| advance(rig, q, j, step, n);
    let late_then_silent = |rig: &mut Rig, q: &mut [f64; JOINTS]| {
        run(rig, q, 200);
        rig.emulated(j)
            .inject(InjectedFault::LateTpdo { syncs: 10 });
        run(rig, q, 30);
        let fb = rig.master.feedback()[j];
        assert_eq!(fb.sync_lag, 2, "the echo reads 10 SYNCs late as 2");
        assert_eq!(fb.answered_cycle(), fb.last_rx_cycle - 2);
        assert_eq!(
            fb.answered_earliest,
            fb.last_rx_cycle - 10,
            "chained from frame to frame, the SYNC answered is exact"
        );
        rig.emulated(j).inject(InjectedFault::Silent);
        run(rig, q, 8);
    };
    late_then_silent(&mut rig, &mut q);
    rig.emulated(j).inject(InjectedFault::Heal);
    run(&mut rig, &mut q, 3);
    let fb = rig.master.feedback()[j];
    assert_eq!(fb.sync_lag, 0);
    assert!(!fb.position_jump, "motion at 0.9 x the limit called a jump");
    assert_eq!(rig.master.check(rig.cycle), Ok(()));
    // The 8 lost answers leave the bound 8 SYNCs early, which only widens the jump allowance,
    // until a fault reset (the robot standing) takes the echo's reading again.
    assert_eq!(fb.answered_cycle() - fb.answered_earliest, 8);
    rig.master.clear_faults();
    let fb = rig.master.feedback()[j];
    assert_eq!(fb.answered_earliest, fb.answered_cycle());
    // The same backlog with a 0.05 rad glitch on the fresh frame is still a jump.
    late_then_silent(&mut rig, &mut q);
    rig.emulated(j)
        .inject(InjectedFault::PositionJump { rad: 0.05 });
    rig.emulated(j).inject(InjectedFault::Heal);
    run(&mut rig, &mut q, 3);
    assert!(rig.master.feedback()[j].position_jump);
}

/// A TPDO1 of `joint`'s drive in Operation Enabled at `q` rad, answering the SYNC of `counter`.
fn tpdo_frame(map: &HardwareMap, joint: usize, counter: u8, q: f64) -> CanFrame {
    let d = map.drives_in_joint_order()[joint].expect("drive");
    let bus = map.buses.iter().find(|b| b.name == d.bus).expect("bus");
    let sw = Cia402State::OperationEnabled.statusword_bits()
        | super::cia402::statusword::REMOTE
        | super::cia402::statusword::sync_echo_bits(counter);
    let msg = codec::Message::Tpdo1 {
        node: d.node_id,
        pdo: codec::Tpdo1 {
            statusword: sw,
            position: d.joint_to_counts(q),
            velocity: 0,
        },
    };
    codec::encode(&msg, bus.fd).expect("frame")
}

#[test]
fn a_drive_whose_first_answers_come_in_a_backlog_is_read_from_the_first_sync_on() {
    // Seen in every VM run: a drive slow to start answers its first SYNCs in a burst up to 24
    // late, split across polls. Here joint j's drive (its emulator silent) is played frame by
    // frame: nothing for 12 cycles, then the answers to SYNCs 1-3 (the last read by the echo as
    // 1 late, truly 9), then those to SYNCs 4-13, moving at 90 % of the speed limit throughout.
    let map = HardwareMap::default_map();
    let mut rig = Rig::with_map(&map);
    let j = 2;
    let bus = map
        .buses
        .iter()
        .position(|b| Some(&b.name) == map.drives_in_joint_order()[j].map(|d| &d.bus))
        .expect("bus");
    rig.emulated(j).inject(InjectedFault::Silent);
    let vmax = map.drives_in_joint_order()[j].expect("drive").max_velocity;
    let per_sync = 0.9 * vmax * 1e-3;
    let q = rig.master.positions();
    let answer = |rig: &mut Rig, syncs: std::ops::RangeInclusive<u8>, glitch: f64| {
        for k in syncs {
            let f = tpdo_frame(&map, j, k, 0.1 + per_sync * f64::from(k) + glitch);
            rig.peers[bus].send(&f).unwrap();
        }
    };
    for _ in 0..12 {
        rig.cycle(&q, false);
    }
    answer(&mut rig, 1..=3, 0.0);
    rig.cycle(&q, false);
    let fb = rig.master.feedback()[j];
    // The SYNC of counter k goes out in cycle k; its answer reads as cycle k + 1.
    assert_eq!(fb.sync_lag, 1, "the echo reads 9 SYNCs late as 1");
    assert_eq!(fb.answered_cycle(), 12);
    assert_eq!(fb.answered_earliest, 4, "the SYNC truly answered");
    answer(&mut rig, 4..=13, 0.0);
    rig.cycle(&q, false);
    let fb = rig.master.feedback()[j];
    assert_eq!((fb.sync_lag, fb.answered_earliest), (0, 14));
    assert!(!fb.position_jump, "motion at 0.9 x the limit called a jump");
    // The answers keep coming, one per cycle, and a 0.05 rad glitch is still a jump.
    answer(&mut rig, 14..=14, 0.0);
    rig.cycle(&q, false);
    assert!(!rig.master.feedback()[j].position_jump);
    answer(&mut rig, 15..=15, 0.05);
    rig.cycle(&q, false);
    assert!(rig.master.feedback()[j].position_jump);
}

#[test]
fn late_tpdos_are_recognised_by_the_sync_echo_even_when_they_keep_coming_every_cycle() {
    let mut rig = Rig::new();
    rig.enable();
    let j = 12;
    rig.emulated(j).inject(InjectedFault::LateTpdo { syncs: 3 });
    let q = rig.master.positions();
    let mut lags = Vec::new();
    for _ in 0..20 {
        rig.cycle(&q, false);
        lags.push(rig.master.feedback()[j].sync_lag);
    }
    // After the delay line fills, one TPDO per cycle arrives again, each 3 SYNCs old.
    assert!(lags[10..].iter().all(|&l| l == 3), "{lags:?}");
    assert_eq!(
        rig.master.check(rig.cycle),
        Err(DriveFault {
            joint: j,
            kind: DriveFaultKind::LateFeedback { lag: 3 }
        })
    );
    rig.emulated(j).inject(InjectedFault::Heal);
    rig.cycle(&q, false);
    rig.cycle(&q, false);
    assert_eq!(rig.master.feedback()[j].sync_lag, 0);
}

#[test]
fn a_jump_on_a_drive_whose_tpdos_stay_late_is_listed_by_faults_of_behind_the_late_feedback() {
    // What lost an injected jump in a CI run: the VM kept the joint's TPDOs late, and the
    // first-fault check answers late feedback for as long as they are. `check_joint` keeps
    // that priority; `faults_of` must show the jump as well.
    let mut rig = Rig::new();
    rig.enable();
    let j = 16;
    rig.emulated(j).inject(InjectedFault::LateTpdo { syncs: 3 });
    let q = rig.master.positions();
    for _ in 0..10 {
        rig.cycle(&q, false);
    }
    let late = DriveFaultKind::LateFeedback { lag: 3 };
    assert_eq!(
        rig.master.faults_of(j, rig.cycle),
        [None, None, None, Some(late), None]
    );
    rig.emulated(j)
        .inject(InjectedFault::PositionJump { rad: 0.05 });
    for _ in 0..6 {
        rig.cycle(&q, false);
    }
    assert_eq!(rig.master.check_joint(j, rig.cycle), Some(late));
    assert_eq!(
        rig.master.faults_of(j, rig.cycle),
        [
            None,
            None,
            None,
            Some(late),
            Some(DriveFaultKind::PositionJump)
        ]
    );
    // Healthy joints list nothing.
    assert_eq!(rig.master.faults_of(0, rig.cycle), [None; 5]);
    assert_eq!(rig.master.faults_of(JOINTS, rig.cycle), [None; 5]);
}

#[test]
fn quick_stop_holds_every_drive_in_quick_stop_active_and_disable_switches_them_off() {
    let mut rig = Rig::new();
    rig.enable();
    let mut q = rig.master.positions();
    for _ in 0..100 {
        q[2] += 0.0005;
        rig.cycle(&q, false);
    }
    rig.master.quick_stop(rig.cycle);
    rig.run_emulators();
    let moving_at_stop = rig.emulated(2).position();
    for _ in 0..200 {
        q[2] += 0.0005; // the stale reference keeps going; the drives must not follow
        rig.cycle(&q, false);
    }
    for (fb, name) in rig.master.feedback().iter().zip(JOINT_NAMES) {
        assert_eq!(fb.state, Cia402State::QuickStopActive, "{name}");
    }
    let stopped = rig.emulated(2).position();
    assert!(rig.emulated(2).velocity().abs() < 1e-6);
    // Ramp-down distance of a joint at 0.5 rad/s with a 40 Hz loop: a few mrad, not 0.1 rad.
    assert!(
        (stopped - moving_at_stop).abs() < 0.01,
        "{moving_at_stop} -> {stopped}"
    );
    rig.master.disable(rig.cycle);
    rig.run_emulators();
    rig.cycle(&q, false);
    rig.cycle(&q, false);
    assert!(rig
        .master
        .feedback()
        .iter()
        .all(|f| f.state == Cia402State::SwitchOnDisabled));
}

#[test]
fn malformed_and_foreign_frames_are_counted_and_change_nothing() {
    let mut rig = Rig::new();
    rig.enable();
    let before = rig.master.feedback()[0];
    let junk = [
        CanFrame::new(0x181, &[0x37, 0x00], false).unwrap(), // TPDO1 too short
        CanFrame::new(0x181, &[0x25, 0, 0, 0, 0, 0, 0, 0], false).unwrap(), // impossible statusword
        CanFrame::new(0x1FF, &[0x40, 0, 0, 0, 0, 0, 0, 0], false).unwrap(), // TPDO1 of node 127, not in the map
        CanFrame::new(0x581, &[0; 8], false).unwrap(),                      // SDO: not our protocol
        CanFrame::new(0x701, &[0x42], false).unwrap(),                      // undefined NMT state
    ];
    for f in &junk {
        rig.peers[0].send(f).unwrap();
    }
    let s0 = rig.master.bus_stats()[0];
    rig.master.poll(rig.cycle + 1);
    let mut s = rig.master.bus_stats()[0];
    s.rx_malformed -= s0.rx_malformed;
    s.rx_bad_statusword -= s0.rx_bad_statusword;
    s.rx_unknown_node -= s0.rx_unknown_node;
    assert_eq!(s.rx_malformed, 3);
    assert_eq!(s.rx_bad_statusword, 1);
    assert_eq!(s.rx_unknown_node, 1);
    assert_eq!(rig.master.feedback()[0].state, before.state);
    assert_eq!(rig.master.feedback()[0].position, before.position);
}

#[test]
fn a_non_finite_command_sends_nothing_and_names_the_joint() {
    let mut rig = Rig::new();
    rig.enable();
    let tx_before: u64 = rig.master.bus_stats().iter().map(|s| s.tx_frames).sum();
    let mut q = rig.master.positions();
    q[7] = f64::NAN;
    assert_eq!(
        rig.master.write(&q, rig.cycle + 1),
        Err(DriveError::NonFinite { joint: 7 })
    );
    let tx_after: u64 = rig.master.bus_stats().iter().map(|s| s.tx_frames).sum();
    assert_eq!(tx_before, tx_after);
}

#[test]
fn a_drive_silent_from_the_start_makes_enabling_fail_naming_its_joint() {
    let mut rig = Rig::new();
    let j = 17;
    rig.emulated(j).inject(InjectedFault::Silent);
    rig.master.set_limits(DriveSetLimits {
        enable_timeout_cycles: 100,
        ..*rig.master.limits()
    });
    let mut result = EnableProgress::InProgress;
    for _ in 0..200 {
        let q = rig.master.positions();
        result = rig.cycle(&q, true);
        if result != EnableProgress::InProgress {
            break;
        }
    }
    assert_eq!(result, EnableProgress::Failed { joint: j });
}

#[test]
fn a_drive_that_faults_again_after_every_reset_fails_enabling_after_the_allowed_resets() {
    let mut rig = Rig::new();
    rig.enable();
    let j = 4;
    let mut result = EnableProgress::InProgress;
    for _ in 0..300 {
        if rig.master.feedback()[j].state != Cia402State::Fault {
            rig.emulated(j).inject(InjectedFault::Emcy { code: 0x7500 });
        }
        let q = rig.master.positions();
        result = rig.cycle(&q, true);
        if matches!(result, EnableProgress::Failed { .. }) {
            break;
        }
    }
    assert_eq!(result, EnableProgress::Failed { joint: j });
}

#[test]
fn bus_off_on_one_bus_is_a_fault_of_its_first_drive() {
    let map = HardwareMap::default_map();
    let buses: Vec<MemoryBus> = map
        .buses
        .iter()
        .map(|b| MemoryBus::with_capacity(&b.name, 2, 64))
        .collect();
    let mut master = DriveSet::new(&map, buses.iter().map(|b| b.endpoint()).collect()).unwrap();
    buses[2].set_bus_off(true);
    master.poll(1);
    let f = master.check(1).unwrap_err();
    assert_eq!(f.kind, DriveFaultKind::BusOff { bus: 2 });
    assert_eq!(
        map.drive_for_joint(JOINT_NAMES[f.joint]).unwrap().bus,
        map.buses[2].name
    );
}

#[test]
fn a_map_with_a_missing_drive_or_a_duplicate_node_or_the_wrong_transport_count_is_refused() {
    let map = HardwareMap::default_map();
    let eps =
        |n: usize| -> Vec<MemoryEndpoint> { (0..n).map(|_| MemoryBus::new().endpoint()).collect() };
    assert_eq!(
        DriveSet::new(&map, eps(2)).unwrap_err(),
        DriveError::TransportCount {
            expected: map.buses.len(),
            got: 2
        }
    );
    let mut m = map.clone();
    m.drives.retain(|d| d.joint != "neck_2_joint");
    assert_eq!(
        DriveSet::new(&m, eps(m.buses.len())).unwrap_err(),
        DriveError::MissingDrive("neck_2_joint")
    );
    let mut m = map.clone();
    let (b0, n0) = (m.drives[0].bus.clone(), m.drives[0].node_id);
    m.drives[1].bus = b0;
    m.drives[1].node_id = n0;
    assert!(matches!(
        DriveSet::new(&m, eps(m.buses.len())).unwrap_err(),
        DriveError::DuplicateNode { .. }
    ));
    let mut m = map.clone();
    m.drives[3].node_id = 0;
    assert!(matches!(
        DriveSet::new(&m, eps(m.buses.len())).unwrap_err(),
        DriveError::BadNode { node: 0, .. }
    ));
    let mut m = map;
    m.drives[3].gear_ratio = 0.0;
    assert!(matches!(
        DriveSet::new(&m, eps(m.buses.len())).unwrap_err(),
        DriveError::BadScale(_)
    ));
}

#[test]
fn a_drive_that_boots_after_the_nmt_start_is_started_again_from_its_heartbeat() {
    let map = HardwareMap::default_map();
    let q0 = initial_posture(&map);
    let mut masters = Vec::new();
    let mut buses = Vec::new();
    for b in &map.buses {
        let bus = MemoryBus::with_capacity(&b.name, 3, 256);
        masters.push(bus.endpoint());
        buses.push(bus);
    }
    let mut master = DriveSet::new(&map, masters).unwrap();
    // NMT start goes out before any drive listens.
    master.start(0).unwrap();
    let mut rig = Rig {
        master,
        emulators: buses
            .iter()
            .enumerate()
            .map(|(i, b)| {
                (
                    b.endpoint(),
                    BusEmulator::from_map(&map, i, &q0, DriveDynamics::default()).unwrap(),
                )
            })
            .collect(),
        peers: buses.iter().map(|b| b.endpoint()).collect(),
        cycle: 0,
        now_ns: 0,
    };
    // The drives' heartbeats say "pre-operational"; the master starts them again and enables.
    let enabled_at = rig.enable();
    assert!(enabled_at > 1 && enabled_at < 200, "{enabled_at}");
    assert!(rig
        .master
        .feedback()
        .iter()
        .all(|f| f.nmt == codec::NmtState::Operational));
}

#[test]
fn disable_is_followed_by_a_sync_so_that_drives_with_synchronous_rpdos_apply_it() {
    // Drives whose RPDO is synchronous (transmission type 1) apply its controlword at the next
    // SYNC, and a disabled controller sends no more: the disable must carry its own SYNC.
    let mut rig = Rig::new();
    rig.enable();
    let q = rig.master.positions();
    rig.cycle(&q, false); // the peers are drained after every cycle
    rig.master.disable(rig.cycle);
    for (bus, peer) in rig.peers.iter_mut().enumerate() {
        let mut seen = Vec::new();
        while let Some(f) = peer.recv().unwrap() {
            seen.push(codec::decode(&f).unwrap());
        }
        let disables = seen
            .iter()
            .filter(|m| {
                matches!(m, codec::Message::Rpdo1 { pdo, .. }
                    if pdo.controlword == cia402::controlword::DISABLE_VOLTAGE)
            })
            .count();
        assert!(disables > 0, "bus {bus}: no disable sent: {seen:?}");
        assert!(
            matches!(seen.last(), Some(codec::Message::Sync { .. })),
            "bus {bus}: the disable is not followed by a SYNC: {seen:?}"
        );
    }
}

#[test]
fn after_a_fault_reset_the_drive_interface_no_longer_reports_the_emcy() {
    use crate::hardware::Drives;
    let mut rig = Rig::new();
    rig.enable();
    let j = 4;
    rig.emulated(j).inject(InjectedFault::Emcy { code: 0x8611 });
    let q = rig.master.positions();
    rig.cycle(&q, false);
    rig.cycle(&q, false);
    let f = Drives::feedback(&rig.master, j);
    assert!(f.fault);
    assert_eq!(f.emcy, Some(0x8611));
    rig.enable();
    // The drive set keeps the code for reports; what the controller reads must not fault the
    // healthy drive again (it did, so a robot that had one EMCY could never be enabled).
    assert_eq!(rig.master.feedback()[j].last_emcy, Some(0x8611));
    let f = Drives::feedback(&rig.master, j);
    assert!(!f.fault && f.enabled, "{f:?}");
    assert_eq!(f.emcy, None);
}

#[test]
fn an_enable_that_failed_on_a_drive_that_kept_faulting_can_be_retried_once_it_stops() {
    let mut rig = Rig::new();
    rig.enable();
    let j = 12;
    rig.emulated(j).inject(InjectedFault::Emcy { code: 0x5441 });
    // The cause stays (an open e-stop chain): every fault reset is answered by a new fault,
    // until the master gives up after its allowance of resets.
    let mut failed = None;
    for _ in 0..400 {
        if !rig.emulated(j).state().is_fault() {
            rig.emulated(j).inject(InjectedFault::Emcy { code: 0x5441 });
        }
        let q = rig.master.positions();
        if let EnableProgress::Failed { joint } = rig.cycle(&q, true) {
            failed = Some(joint);
            break;
        }
    }
    assert_eq!(
        failed,
        Some(j),
        "the enable did not give up on the faulting drive"
    );
    // The cause is gone: a new enable walks every drive up again, resets and timeout afresh.
    let mut outcome = EnableProgress::InProgress;
    for _ in 0..200 {
        let q = rig.master.positions();
        outcome = rig.cycle(&q, true);
        if outcome != EnableProgress::InProgress {
            break;
        }
    }
    assert_eq!(outcome, EnableProgress::AllEnabled);
    assert_eq!(rig.emulated(j).state(), Cia402State::OperationEnabled);
}

#[test]
fn a_drive_that_quick_stops_on_its_own_is_held_there_and_not_enabled_again() {
    let mut rig = Rig::new();
    rig.enable();
    let j = 3;
    let mut q = rig.master.positions();
    for _ in 0..50 {
        q[j] += 0.0005;
        rig.cycle(&q, false);
    }
    rig.emulated(j).inject(InjectedFault::QuickStop);
    for _ in 0..5 {
        rig.cycle(&q, false);
    }
    // The input is released (the button let go): Enable Operation would now enable the drive
    // again (transition 16), jumping it to the command it stopped following.
    rig.emulated(j).inject(InjectedFault::Heal);
    for i in 0..300 {
        q[j] += 0.0005; // the controller's command keeps going; the stopped drive must not follow
        rig.cycle(&q, false);
        assert_eq!(
            rig.emulated(j).state(),
            Cia402State::QuickStopActive,
            "cycle {i}: the master enabled the drive again"
        );
    }
    assert!(rig.emulated(j).velocity().abs() < 1e-6);
    for (k, fb) in rig.master.feedback().iter().enumerate() {
        if k != j {
            assert_eq!(fb.state, Cia402State::OperationEnabled, "joint {k}");
        }
    }
    // Enabled again only by a new enable walk (after the controller's fault reset).
    rig.enable();
    assert_eq!(rig.emulated(j).state(), Cia402State::OperationEnabled);
}
