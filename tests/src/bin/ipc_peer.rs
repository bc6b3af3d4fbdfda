//! Second process of the cross-process IPC tests (`tests/tests/ipc_*.rs`).
//!
//! The tests must show that payloads cross a process boundary through iceoryx2 and that a crashed
//! process does not poison the next run, so this peer runs in its own process:
//!
//! - `ipc_peer echo PREFIX ROUNDS`: subscribes to every payload type on `PREFIX/in/<service>` and
//!   sends each sample back on `PREFIX/out/<service>`, copied in shared memory with its own
//!   receive time in `timestamp_ns` (after checking `version`); exits after `ROUNDS` samples of
//!   every type.
//! - `ipc_peer publish PREFIX RUN`: publishes RobotState at about 1 kHz with `path_id = RUN` and an
//!   RgbdFrame every 100 cycles on `PREFIX/...`, holding one frame loaned at all times (so a
//!   `SIGKILL` leaves a loan, a publisher and a node behind); stops when stdin closes.
//!
//! Both print `ready` on stdout once every port exists.

use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use ipc_schema::ports::{self, IpcNode, Message, Publisher, Subscriber};
use ipc_schema::{
    monotonic_ns, service, CanFrameMsg, DoughState, EStop, FaultReport, PlanStatus, RgbdFrame,
    RobotState, RtCommand, RtStats, ToolPath, SCHEMA_VERSION,
};

/// Longest a peer runs: a test that forgets it must not leave it spinning.
const LIFETIME: Duration = Duration::from_secs(120);

/// Fields the echo touches, by name, to show it reads the payload rather than relaying bytes.
trait Echoed {
    fn version_ok(&self) -> bool;
    fn set_timestamp(&mut self, t: u64);
}

macro_rules! versioned {
    ($($t:ty),+) => {$(
        impl Echoed for $t {
            fn version_ok(&self) -> bool {
                self.version == SCHEMA_VERSION
            }
            fn set_timestamp(&mut self, t: u64) {
                self.timestamp_ns = t;
            }
        }
    )+};
}
versioned!(
    RgbdFrame,
    DoughState,
    ToolPath,
    PlanStatus,
    RobotState,
    RtStats,
    FaultReport,
    EStop,
    RtCommand
);

impl Echoed for CanFrameMsg {
    fn version_ok(&self) -> bool {
        true
    }
    fn set_timestamp(&mut self, t: u64) {
        self.timestamp_ns = t;
    }
}

struct Echo<T: Message + Echoed> {
    name: &'static str,
    input: Subscriber<T>,
    output: Publisher<T>,
    echoed: usize,
}

impl<T: Message + Echoed> Echo<T> {
    fn new(node: &IpcNode, prefix: &str, name: &'static str) -> Result<Self> {
        Ok(Self {
            name,
            input: ports::subscriber::<T>(node, &format!("{prefix}/in/{name}"))?,
            output: ports::publisher::<T>(node, &format!("{prefix}/out/{name}"))?,
            echoed: 0,
        })
    }

    fn poll(&mut self) -> Result<()> {
        let Some(sample) = self.input.receive().map_err(ports::IpcError::Receive)? else {
            return Ok(());
        };
        let received_at = monotonic_ns();
        if !sample.payload().version_ok() {
            bail!("{}: schema version mismatch", self.name);
        }
        let mut out = self.output.loan_uninit().map_err(ports::IpcError::Loan)?;
        // SAFETY: both pointers address one properly aligned `T` in distinct shared-memory
        // chunks (a received and a freshly loaned sample), so they cannot overlap; `T` is plain
        // data (`ZeroCopySend`, no pointers), so a byte copy is a valid value.
        unsafe {
            std::ptr::copy_nonoverlapping(
                sample.payload() as *const T,
                out.payload_mut().as_mut_ptr(),
                1,
            )
        };
        // SAFETY: the copy above initialised the whole payload.
        let mut out = unsafe { out.assume_init() };
        out.payload_mut().set_timestamp(received_at);
        out.send().map_err(ports::IpcError::Send)?;
        self.echoed += 1;
        Ok(())
    }
}

fn echo(prefix: &str, rounds: usize) -> Result<()> {
    let node = ports::open_node("ipc_peer_echo")?;
    let mut frame = Echo::<RgbdFrame>::new(&node, prefix, "rgbd_frame")?;
    let mut dough = Echo::<DoughState>::new(&node, prefix, "dough_state")?;
    let mut path = Echo::<ToolPath>::new(&node, prefix, "tool_path")?;
    let mut plan = Echo::<PlanStatus>::new(&node, prefix, "plan_status")?;
    let mut state = Echo::<RobotState>::new(&node, prefix, "robot_state")?;
    let mut stats = Echo::<RtStats>::new(&node, prefix, "rt_stats")?;
    let mut fault = Echo::<FaultReport>::new(&node, prefix, "fault")?;
    let mut estop = Echo::<EStop>::new(&node, prefix, "estop")?;
    let mut command = Echo::<RtCommand>::new(&node, prefix, "rt_command")?;
    let mut can = Echo::<CanFrameMsg>::new(&node, prefix, "canbus")?;
    ready()?;
    let start = Instant::now();
    loop {
        frame.poll()?;
        dough.poll()?;
        path.poll()?;
        plan.poll()?;
        state.poll()?;
        stats.poll()?;
        fault.poll()?;
        estop.poll()?;
        command.poll()?;
        can.poll()?;
        let counts = [
            frame.echoed,
            dough.echoed,
            path.echoed,
            plan.echoed,
            state.echoed,
            stats.echoed,
            fault.echoed,
            estop.echoed,
            command.echoed,
            can.echoed,
        ];
        if counts.iter().all(|&c| c >= rounds) {
            return Ok(());
        }
        if start.elapsed() > LIFETIME {
            bail!("echo: gave up after {LIFETIME:?} with counts {counts:?}");
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

fn publish(prefix: &str, run: u64) -> Result<()> {
    let node = ports::open_node("ipc_peer_publish")?;
    let states =
        ports::publisher::<RobotState>(&node, &format!("{prefix}/{}", service::ROBOT_STATE))?;
    let frames =
        ports::publisher::<RgbdFrame>(&node, &format!("{prefix}/{}", service::RGBD_FRAME))?;
    // A frame "being written" when the kill comes: its chunk stays loaned by a dead process.
    let mut held = ports::loan_default(&frames)?;
    held.payload_mut().seq = u64::MAX;

    let stop = Arc::new(AtomicBool::new(false));
    let stop_reader = Arc::clone(&stop);
    std::thread::spawn(move || {
        let mut sink = Vec::new();
        // EOF (or an error) on stdin: the test wants us gone.
        let _ = std::io::stdin().read_to_end(&mut sink);
        stop_reader.store(true, Ordering::Relaxed);
    });
    ready()?;
    let start = Instant::now();
    let mut cycle = 0u64;
    while !stop.load(Ordering::Relaxed) && start.elapsed() < LIFETIME {
        let mut sample = ports::loan_default(&states)?;
        let s = sample.payload_mut();
        s.cycle = cycle;
        s.path_id = run;
        s.timestamp_ns = monotonic_ns();
        sample.send().map_err(ports::IpcError::Send)?;
        if cycle.is_multiple_of(100) {
            let mut frame = ports::loan_default(&frames)?;
            let f = frame.payload_mut();
            f.seq = cycle;
            f.width = 2;
            f.height = 1;
            f.rgb[..6].copy_from_slice(&[run as u8; 6]);
            f.timestamp_ns = monotonic_ns();
            frame.send().map_err(ports::IpcError::Send)?;
        }
        cycle += 1;
        std::thread::sleep(Duration::from_millis(1));
    }
    drop(held);
    Ok(())
}

fn ready() -> Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "ready")?;
    out.flush()?;
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>()
        .as_slice()
    {
        ["echo", prefix, rounds] => echo(prefix, rounds.parse().context("ROUNDS must be a count")?),
        ["publish", prefix, run] => publish(prefix, run.parse().context("RUN must be an integer")?),
        _ => bail!("usage: ipc_peer echo PREFIX ROUNDS | ipc_peer publish PREFIX RUN"),
    }
}
