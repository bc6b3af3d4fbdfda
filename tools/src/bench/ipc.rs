//! `rodyman bench ipc`: publish-to-receive latency of iceoryx2 between two processes, against a
//! Unix-domain socket carrying the same number of bytes, measured in the same run.
//!
//! The figure that matters for the stack is how long a RobotState (rt_control -> planner, plant)
//! and an RgbdFrame (camera -> perception) take from "ready in the producer" to "readable in the
//! consumer". Method, per payload kind: `warmup` untimed samples over each transport, then
//! `samples` per transport in alternating blocks of `--block` samples (iceoryx2, socket,
//! iceoryx2, ...), so that both transports see the same machine load over the run:
//!
//! - iceoryx2: the producer loans the sample in shared memory and writes a whole payload into it
//!   the way the stack's producer of that kind does (not timed): a RobotState through
//!   `ports::loan_default`, an RgbdFrame through `ipc_schema::frame::loan_frame` copying a
//!   1280 x 960 RGB + depth image from a separate 6.1 MB buffer, as the plant's camera does. It
//!   then writes `monotonic_ns()` into `timestamp_ns` and sends. The consumer (a second process:
//!   this executable with the hidden `--peer` flag) polls `receive()` and subtracts the timestamp
//!   from its own `monotonic_ns()` on arrival. One clock (CLOCK_MONOTONIC) serves both
//!   processes, so no round-trip halving is needed.
//! - socket: the same bytes in a preallocated buffer, the timestamp at the same offset, written
//!   with `write_all` to a connected `UnixStream`; the consumer polls non-blocking reads until the
//!   last byte is in and takes its time then. Polling on both sides keeps scheduler wake-up out of
//!   both figures, which favours the socket.
//!
//! Why blocks and not sample by sample (issue 7): each socket sample of a frame copies 6 MB
//! through the kernel on both sides, which evicts from the consumer's caches what its next
//! `receive()` touches; interleaved sample by sample, that added about 1 us to every iceoryx2
//! frame (p50 0.35-0.5 us without the socket legs, 1.3-1.9 us with them, producer writing
//! nothing). In blocks only the first iceoryx2 sample of a block follows a socket leg.
//!
//! After each sample the consumer acknowledges over the same transport (not timed), so there is
//! never more than one sample in flight and no queueing in the figures. The producer also times
//! its `send()` call and the loan-and-write of each sample (`send_us`, `loan_write_us`; neither
//! is the latency: the consumer can hold the sample before `send()` returns).

use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::mem::{offset_of, size_of};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use ipc_schema::frame::{loan_frame, FrameImage};
use ipc_schema::ports::{self, Loaned, Message, Publisher, Qos, Subscriber};
use ipc_schema::{monotonic_ns, RgbdFrame, RobotState, MAX_IMAGE_HEIGHT, MAX_IMAGE_WIDTH};
use serde::Serialize;

use crate::bench::stats::{summarize, Summary};

/// `rodyman bench ipc` arguments.
#[derive(Debug, clap::Parser)]
#[command(
    about = "iceoryx2 publish-to-receive latency against a Unix-domain socket, two processes"
)]
struct Args {
    /// Print JSON (default: a markdown table).
    #[arg(long)]
    json: bool,
    /// Timed RobotState samples per transport.
    #[arg(long, default_value_t = 20_000)]
    samples: usize,
    /// Timed RgbdFrame samples per transport (default: min(samples, 500); each costs a 6.1 MB
    /// socket transfer).
    #[arg(long)]
    frame_samples: Option<usize>,
    /// Untimed samples first, per kind and transport (connection set-up, page faults).
    #[arg(long, default_value_t = 200)]
    warmup: usize,
    /// Consecutive samples over one transport before switching to the other (1: interleaved
    /// sample by sample, the method before issue 7).
    #[arg(long, default_value_t = 20)]
    block: usize,
    /// SCHED_FIFO priority of both processes (0: normal scheduling). On a loaded machine a polling
    /// consumer under normal scheduling is preempted for milliseconds; where SCHED_FIFO is not
    /// permitted the benchmark warns and runs with normal scheduling.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u8).range(0..=99))]
    rt_priority: u8,
    /// Internal: run as the consumer process on this service prefix.
    #[arg(long, hide = true)]
    peer: Option<String>,
    /// Internal: the consumer's socket path.
    #[arg(long, hide = true)]
    uds: Option<PathBuf>,
}

/// Both processes poll without sleeping. A SCHED_FIFO thread that runs more than
/// `sched_rt_runtime_us` (950 ms by default) of each second is throttled for the rest of it, which
/// would show up as a 50 ms "latency": after BUSY of polling the consumer flags its last
/// acknowledgement with PAUSE_FLAG and both sleep, outside any timed interval.
const BUSY: Duration = Duration::from_millis(400);
const PAUSE: Duration = Duration::from_millis(80);
const PAUSE_FLAG: u64 = 1 << 63;

/// A consumer that makes no progress for this long has failed (a crashed peer, a lost sample).
const STALL: Duration = Duration::from_secs(20);

/// A payload kind of the benchmark: where its sequence number and timestamp live, so that the
/// socket carries them at the same offsets as the shared-memory sample, and how its producer in
/// the stack writes a sample.
trait Kind: Message + Sized {
    const NAME: &'static str;
    const SEQ_OFFSET: usize;
    const TS_OFFSET: usize;
    /// What the producer writes each sample from.
    type Source;
    fn source() -> Self::Source;
    /// Loans a sample and writes a whole payload into it, as the stack's producer does.
    fn loan_written(
        publisher: &Publisher<Self>,
        source: &Self::Source,
        seq: u64,
    ) -> Result<Loaned<Self>>;
    fn seq_ts(&self) -> (u64, u64);
    fn set_seq_ts(&mut self, seq: u64, ts: u64);
}

impl Kind for RobotState {
    const NAME: &'static str = "robot_state";
    const SEQ_OFFSET: usize = offset_of!(RobotState, cycle);
    const TS_OFFSET: usize = offset_of!(RobotState, timestamp_ns);
    type Source = ();
    fn source() {}
    fn loan_written(publisher: &Publisher<Self>, _: &(), _: u64) -> Result<Loaned<Self>> {
        Ok(ports::loan_default(publisher)?)
    }
    fn seq_ts(&self) -> (u64, u64) {
        (self.cycle, self.timestamp_ns)
    }
    fn set_seq_ts(&mut self, seq: u64, ts: u64) {
        self.cycle = seq;
        self.timestamp_ns = ts;
    }
}

/// The image the benchmark's camera publishes: a full-size frame (the head camera's 1280 x 960,
/// hw_config's default) in buffers of its own, like the plant's render buffers.
struct CameraImage {
    rgb: Vec<u8>,
    depth: Vec<u16>,
}

impl Kind for RgbdFrame {
    const NAME: &'static str = "rgbd_frame";
    const SEQ_OFFSET: usize = offset_of!(RgbdFrame, seq);
    const TS_OFFSET: usize = offset_of!(RgbdFrame, timestamp_ns);
    type Source = CameraImage;
    fn source() -> CameraImage {
        let n = MAX_IMAGE_WIDTH * MAX_IMAGE_HEIGHT;
        // Not all zeros, so that nothing along the way can take a shortcut for zero pages.
        CameraImage {
            rgb: (0..n * 3).map(|i| (i * 7 + i / 4093) as u8).collect(),
            depth: (0..n).map(|i| 500 + (i % 1500) as u16).collect(),
        }
    }
    fn loan_written(
        publisher: &Publisher<Self>,
        image: &CameraImage,
        seq: u64,
    ) -> Result<Loaned<Self>> {
        let image = FrameImage {
            width: MAX_IMAGE_WIDTH as u32,
            height: MAX_IMAGE_HEIGHT as u32,
            intrinsics: [1000.0, 1000.0, 639.5, 479.5],
            rgb: &image.rgb,
            depth_mm: Some(&image.depth),
        };
        // The timestamp is written again right before send.
        Ok(loan_frame(publisher, &image, seq, 0)?)
    }
    fn seq_ts(&self) -> (u64, u64) {
        (self.seq, self.timestamp_ns)
    }
    fn set_seq_ts(&mut self, seq: u64, ts: u64) {
        self.seq = seq;
        self.timestamp_ns = ts;
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Iceoryx2,
    Socket,
}

/// `count` consecutive samples over one transport; warm-up legs are not timed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Leg {
    transport: Transport,
    count: usize,
    timed: bool,
}

/// The order of one kind's samples, the same in both processes: `warmup` of each transport, then
/// `samples` of each in alternating blocks of `block`.
fn legs(warmup: usize, samples: usize, block: usize) -> Vec<Leg> {
    let mut legs = Vec::new();
    for transport in [Transport::Iceoryx2, Transport::Socket] {
        if warmup > 0 {
            legs.push(Leg {
                transport,
                count: warmup,
                timed: false,
            });
        }
    }
    let mut left = samples;
    while left > 0 {
        let count = left.min(block);
        for transport in [Transport::Iceoryx2, Transport::Socket] {
            legs.push(Leg {
                transport,
                count,
                timed: true,
            });
        }
        left -= count;
    }
    legs
}

/// Acknowledgements: one u64 (the measured latency in ns) per sample, never more than one queued.
const ACK_QOS: Qos = Qos {
    history_size: 0,
    subscriber_buffer_size: 2,
    subscriber_max_borrowed_samples: 1,
    max_publishers: 1,
    max_subscribers: 1,
    max_nodes: 2,
    safe_overflow: false,
    publisher_max_loans: 1,
};

/// Frames are slow over the socket: fewer warm-up rounds, enough to touch every chunk once.
fn frame_warmup(warmup: usize) -> usize {
    warmup.min(50)
}

fn service(prefix: &str, kind: &str) -> String {
    format!("{prefix}/{kind}")
}

/// Entry point.
pub fn run(args: &[String]) -> Result<()> {
    let args: Args = crate::cli::parse("bench ipc", args)?;
    let frame_samples = args.frame_samples.unwrap_or(args.samples.min(500));
    if args.samples == 0 || frame_samples == 0 || args.block == 0 {
        bail!("--samples, --frame-samples and --block must be at least 1");
    }
    match (&args.peer, &args.uds) {
        (Some(prefix), Some(uds)) => {
            set_fifo(args.rt_priority);
            consumer(prefix, uds, &args, frame_samples)
        }
        (None, None) => producer(&args, frame_samples),
        _ => bail!("--peer and --uds go together (internal flags)"),
    }
}

/// Everything measured for one payload kind.
#[derive(Debug, Serialize)]
struct KindReport {
    payload_bytes: usize,
    iceoryx2_us: Summary,
    uds_us: Summary,
    /// Socket p50 over iceoryx2 p50.
    ratio_p50: f64,
    /// Socket p99 over iceoryx2 p99.
    ratio_p99: f64,
    /// Time to loan one sample and write a whole payload into it as the stack's producer does
    /// (RobotState: `ports::loan_default`; RgbdFrame: `ipc_schema::frame::loan_frame` copying a
    /// 1280 x 960 image), not part of the latency.
    loan_write_us: Summary,
    /// Duration of the producer's `send()` call. Not the latency: the sample can be in the
    /// consumer's hands before `send()` returns.
    send_us: Summary,
}

#[derive(Debug, Serialize)]
struct Goals {
    iceoryx2_p50_le_1us_robot_state: bool,
    iceoryx2_p50_le_1us_rgbd_frame: bool,
    rgbd_frame_ratio_p50_ge_10: bool,
}

#[derive(Debug, Serialize)]
struct Machine {
    kernel: String,
    cpu: String,
    cpus: usize,
    scheduling: String,
    loadavg_1m_at_start: f64,
    loadavg_1m_at_end: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    robot_state: KindReport,
    rgbd_frame: KindReport,
    goals: Goals,
    method: String,
    /// Samples per transport in one block.
    block: usize,
    machine: Machine,
}

/// Removes the socket file and kills the consumer if the producer leaves early.
struct Session {
    child: Option<Child>,
    socket: PathBuf,
}

impl Drop for Session {
    fn drop(&mut self) {
        if let Some(child) = self.child.as_mut() {
            if let Ok(None) = child.try_wait() {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
        let _ = std::fs::remove_file(&self.socket);
    }
}

/// Switches the calling thread to SCHED_FIFO at `priority` (0: leave it); returns the policy in
/// effect, for the report.
fn set_fifo(priority: u8) -> String {
    if priority == 0 {
        return "SCHED_OTHER".to_owned();
    }
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread; the call only changes
    // scheduling attributes.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        format!("SCHED_FIFO {priority}")
    } else {
        eprintln!(
            "bench ipc: SCHED_FIFO {priority} not permitted ({}); measuring with normal scheduling",
            std::io::Error::last_os_error()
        );
        "SCHED_OTHER".to_owned()
    }
}

fn producer(args: &Args, frame_samples: usize) -> Result<()> {
    let load_start = loadavg();
    let pid = std::process::id();
    let prefix = format!("rodyman/bench/ipc/{pid}");
    let socket = std::env::temp_dir().join(format!("rodyman-bench-ipc-{pid}.sock"));
    let _ = std::fs::remove_file(&socket);
    let mut session = Session {
        child: None,
        socket: socket.clone(),
    };
    let listener = UnixListener::bind(&socket)
        .with_context(|| format!("cannot bind the baseline socket {}", socket.display()))?;

    let node = ports::open_node("rodyman_bench_ipc")?;
    let state_pub = ports::publisher::<RobotState>(&node, &service(&prefix, RobotState::NAME))?;
    let frame_pub = ports::publisher::<RgbdFrame>(&node, &service(&prefix, RgbdFrame::NAME))?;
    let acks = ports::subscriber_with::<u64>(&node, &service(&prefix, "ack"), &ACK_QOS)?;

    let exe = std::env::current_exe().context("cannot find the rodyman executable")?;
    let mut child = Command::new(exe)
        .args(["bench", "ipc", "--peer", &prefix, "--uds"])
        .arg(&socket)
        .args(["--samples", &args.samples.to_string()])
        .args(["--frame-samples", &frame_samples.to_string()])
        .args(["--warmup", &args.warmup.to_string()])
        .args(["--block", &args.block.to_string()])
        .args(["--rt-priority", &args.rt_priority.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("cannot start the consumer process")?;
    let child_out = child.stdout.take().context("consumer stdout")?;
    session.child = Some(child);
    let mut line = String::new();
    BufReader::new(child_out)
        .read_line(&mut line)
        .context("consumer stdout")?;
    if line.trim() != "ready" {
        bail!("the consumer process did not start (see its error above)");
    }
    let (mut stream, _) = listener.accept().context("consumer did not connect")?;
    let scheduling = set_fifo(args.rt_priority);

    eprintln!(
        "bench ipc: {} RobotState and {} RgbdFrame samples per transport (+{} warm-up), two processes",
        args.samples, frame_samples, args.warmup
    );
    let robot_state = measure(
        &state_pub,
        &acks,
        &mut stream,
        &legs(args.warmup, args.samples, args.block),
    )?;
    let rgbd_frame = measure(
        &frame_pub,
        &acks,
        &mut stream,
        &legs(frame_warmup(args.warmup), frame_samples, args.block),
    )?;

    let status = session
        .child
        .as_mut()
        .map(|c| c.wait())
        .transpose()
        .context("consumer process")?;
    if let Some(status) = status.filter(|s| !s.success()) {
        bail!("the consumer process failed ({status})");
    }

    let goals = Goals {
        iceoryx2_p50_le_1us_robot_state: robot_state.iceoryx2_us.p50 <= 1.0,
        iceoryx2_p50_le_1us_rgbd_frame: rgbd_frame.iceoryx2_us.p50 <= 1.0,
        rgbd_frame_ratio_p50_ge_10: rgbd_frame.ratio_p50 >= 10.0,
    };
    let report = Report {
        robot_state,
        rgbd_frame,
        goals,
        method: format!(
            "two processes on one machine; one-way latency from the producer's CLOCK_MONOTONIC \
             stamp right before send to the consumer's on arrival, consumer polling; before each \
             sample the producer writes a whole payload into the loaned sample as the stack's \
             producer does, not timed (RgbdFrame: ipc_schema::frame::loan_frame copies a \
             1280x960 RGB + depth image from a separate 6.1 MB buffer with streaming stores, as \
             the plant's camera); iceoryx2 zero-copy samples vs the same byte count over a Unix \
             stream socket, in the same run in alternating blocks of {} samples per transport \
             (iceoryx2 first) after {} and {} untimed warm-up samples of each transport for \
             RobotState and RgbdFrame; only the first iceoryx2 sample of a block follows socket \
             transfers",
            args.block,
            args.warmup,
            frame_warmup(args.warmup)
        ),
        block: args.block,
        machine: Machine {
            kernel: read_trim("/proc/sys/kernel/osrelease"),
            cpu: cpu_model(),
            cpus: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1),
            scheduling,
            loadavg_1m_at_start: load_start,
            loadavg_1m_at_end: loadavg(),
        },
    };
    if args.json {
        crate::outln!("{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        print_table(&report)?;
    }
    Ok(())
}

/// Producer side for one kind, leg after leg.
fn measure<T: Kind>(
    publisher: &Publisher<T>,
    acks: &Subscriber<u64>,
    stream: &mut UnixStream,
    legs: &[Leg],
) -> Result<KindReport> {
    let bytes = size_of::<T>();
    let source = T::source();
    let mut buffer = vec![0u8; bytes];
    let mut ack = [0u8; 8];
    let samples: usize = legs
        .iter()
        .filter(|l| l.timed)
        .map(|l| l.count)
        .sum::<usize>()
        / 2;
    let mut iox = Vec::with_capacity(samples);
    let mut uds = Vec::with_capacity(samples);
    let mut loan = Vec::with_capacity(samples);
    let mut send = Vec::with_capacity(samples);
    let (mut iox_seq, mut uds_seq) = (0u64, 0u64);
    for leg in legs {
        for _ in 0..leg.count {
            let ack = match leg.transport {
                Transport::Iceoryx2 => {
                    let loan_start = monotonic_ns();
                    let mut sample = T::loan_written(publisher, &source, iox_seq)?;
                    let stamp = monotonic_ns();
                    sample.payload_mut().set_seq_ts(iox_seq, stamp);
                    sample.send().map_err(ports::IpcError::Send)?;
                    let sent = monotonic_ns();
                    iox_seq += 1;
                    let ack = wait_sample(acks, "acknowledgement")?;
                    if leg.timed {
                        loan.push((stamp - loan_start) as f64 / 1e3);
                        send.push((sent - stamp) as f64 / 1e3);
                        iox.push((ack & !PAUSE_FLAG) as f64 / 1e3);
                    }
                    ack
                }
                Transport::Socket => {
                    buffer[T::SEQ_OFFSET..T::SEQ_OFFSET + 8]
                        .copy_from_slice(&uds_seq.to_ne_bytes());
                    buffer[T::TS_OFFSET..T::TS_OFFSET + 8]
                        .copy_from_slice(&monotonic_ns().to_ne_bytes());
                    stream.write_all(&buffer).context("baseline socket write")?;
                    stream
                        .read_exact(&mut ack)
                        .context("baseline socket acknowledgement")?;
                    uds_seq += 1;
                    let ack = u64::from_ne_bytes(ack);
                    if leg.timed {
                        uds.push((ack & !PAUSE_FLAG) as f64 / 1e3);
                    }
                    ack
                }
            };
            if ack & PAUSE_FLAG != 0 {
                // The consumer sleeps PAUSE now; start again once it is surely polling.
                std::thread::sleep(PAUSE + PAUSE / 4);
            }
        }
    }
    let iceoryx2_us = summarize(&iox);
    let uds_us = summarize(&uds);
    Ok(KindReport {
        payload_bytes: bytes,
        ratio_p50: uds_us.p50 / iceoryx2_us.p50,
        ratio_p99: uds_us.p99 / iceoryx2_us.p99,
        iceoryx2_us,
        uds_us,
        loan_write_us: summarize(&loan),
        send_us: summarize(&send),
    })
}

/// Polls `subscriber` until a sample arrives and returns its payload value.
fn wait_sample(subscriber: &Subscriber<u64>, what: &str) -> Result<u64> {
    let start = Instant::now();
    let mut spins = 0u32;
    loop {
        if let Some(s) = subscriber.receive().map_err(ports::IpcError::Receive)? {
            return Ok(*s.payload());
        }
        std::hint::spin_loop();
        spins = spins.wrapping_add(1);
        if spins.is_multiple_of(4096) && start.elapsed() > STALL {
            bail!("no {what} within {STALL:?}: the other process stopped");
        }
    }
}

/// The consumer process: receives every sample of both kinds in the producer's order and
/// acknowledges each with its measured latency.
fn consumer(prefix: &str, socket: &Path, args: &Args, frame_samples: usize) -> Result<()> {
    let mut stream = UnixStream::connect(socket)
        .with_context(|| format!("cannot connect to {}", socket.display()))?;
    stream.set_nonblocking(true).context("baseline socket")?;
    let node = ports::open_node("rodyman_bench_ipc_peer")?;
    let states = ports::subscriber::<RobotState>(&node, &service(prefix, RobotState::NAME))?;
    let frames = ports::subscriber::<RgbdFrame>(&node, &service(prefix, RgbdFrame::NAME))?;
    let acks = ports::publisher_with::<u64>(&node, &service(prefix, "ack"), &ACK_QOS)?;
    // The producer's handshake, not output for a reader: a producer that has gone is an error.
    writeln!(std::io::stdout(), "ready").context("telling the producer we are ready")?;
    std::io::stdout().flush()?;
    let mut busy_since = Instant::now();
    consume(
        &mut busy_since,
        &states,
        &acks,
        &mut stream,
        &legs(args.warmup, args.samples, args.block),
    )?;
    consume(
        &mut busy_since,
        &frames,
        &acks,
        &mut stream,
        &legs(frame_warmup(args.warmup), frame_samples, args.block),
    )?;
    // Ports go before the node.
    drop((states, frames, acks));
    drop(node);
    Ok(())
}

/// PAUSE_FLAG when the consumer has polled for BUSY since its last pause (it sleeps right after
/// sending the acknowledgement that carries the flag).
fn pause_due(busy_since: &Instant) -> u64 {
    if busy_since.elapsed() > BUSY {
        PAUSE_FLAG
    } else {
        0
    }
}

fn pause_if(flag: u64, busy_since: &mut Instant) {
    if flag != 0 {
        std::thread::sleep(PAUSE);
        *busy_since = Instant::now();
    }
}

fn consume<T: Kind>(
    busy_since: &mut Instant,
    subscriber: &Subscriber<T>,
    acks: &Publisher<u64>,
    stream: &mut UnixStream,
    legs: &[Leg],
) -> Result<()> {
    let mut buffer = vec![0u8; size_of::<T>()];
    let (mut iox_seq, mut uds_seq) = (0u64, 0u64);
    for leg in legs {
        for _ in 0..leg.count {
            match leg.transport {
                Transport::Iceoryx2 => {
                    let latency = receive_one(subscriber, iox_seq)?;
                    iox_seq += 1;
                    let flag = pause_due(busy_since);
                    acks.send_copy(latency | flag)
                        .map_err(ports::IpcError::Send)?;
                    pause_if(flag, busy_since);
                }
                Transport::Socket => {
                    read_exact_polling(stream, &mut buffer)?;
                    let now = monotonic_ns();
                    let field = |at: usize| {
                        let mut b = [0u8; 8];
                        b.copy_from_slice(&buffer[at..at + 8]);
                        u64::from_ne_bytes(b)
                    };
                    if field(T::SEQ_OFFSET) != uds_seq {
                        bail!(
                            "{}: socket carried sample {} instead of {uds_seq}",
                            T::NAME,
                            field(T::SEQ_OFFSET)
                        );
                    }
                    uds_seq += 1;
                    let latency = now.saturating_sub(field(T::TS_OFFSET));
                    let flag = pause_due(busy_since);
                    write_all_polling(stream, &(latency | flag).to_ne_bytes())?;
                    pause_if(flag, busy_since);
                }
            }
        }
    }
    Ok(())
}

/// Polls for iceoryx2 sample `seq` and returns its latency in ns.
fn receive_one<T: Kind>(subscriber: &Subscriber<T>, seq: u64) -> Result<u64> {
    let start = Instant::now();
    let mut spins = 0u32;
    loop {
        if let Some(sample) = subscriber.receive().map_err(ports::IpcError::Receive)? {
            let now = monotonic_ns();
            let (got, ts) = sample.payload().seq_ts();
            if got != seq {
                bail!(
                    "{}: expected sample {seq}, got {got} (lost or reordered)",
                    T::NAME
                );
            }
            return Ok(now.saturating_sub(ts));
        }
        std::hint::spin_loop();
        spins = spins.wrapping_add(1);
        if spins.is_multiple_of(4096) && start.elapsed() > STALL {
            bail!("{}: no sample {seq} within {STALL:?}", T::NAME);
        }
    }
}

fn read_exact_polling(stream: &mut UnixStream, buf: &mut [u8]) -> Result<()> {
    let mut filled = 0;
    let start = Instant::now();
    while filled < buf.len() {
        match stream.read(&mut buf[filled..]) {
            Ok(0) => bail!("the producer closed the baseline socket"),
            Ok(n) => filled += n,
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                std::hint::spin_loop();
                if start.elapsed() > STALL {
                    bail!("no socket data within {STALL:?}");
                }
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(anyhow!(e).context("baseline socket read")),
        }
    }
    Ok(())
}

fn write_all_polling(stream: &mut UnixStream, mut buf: &[u8]) -> Result<()> {
    let start = Instant::now();
    while !buf.is_empty() {
        match stream.write(buf) {
            Ok(0) => bail!("the baseline socket refused data"),
            Ok(n) => buf = &buf[n..],
            Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::Interrupted => {
                if start.elapsed() > STALL {
                    bail!("socket write stalled for {STALL:?}");
                }
            }
            Err(e) => return Err(anyhow!(e).context("baseline socket write")),
        }
    }
    Ok(())
}

fn print_table(r: &Report) -> Result<()> {
    crate::outln!(
        "| payload | bytes | transport | p50 us | p99 us | max us | socket/iceoryx2 p50 |"
    )?;
    crate::outln!("| --- | ---: | --- | ---: | ---: | ---: | ---: |")?;
    for (name, k) in [("RobotState", &r.robot_state), ("RgbdFrame", &r.rgbd_frame)] {
        crate::outln!(
            "| {name} | {} | iceoryx2 | {:.2} | {:.2} | {:.2} | {:.1} |",
            k.payload_bytes,
            k.iceoryx2_us.p50,
            k.iceoryx2_us.p99,
            k.iceoryx2_us.max,
            k.ratio_p50
        )?;
        crate::outln!(
            "| {name} | {} | Unix socket | {:.2} | {:.2} | {:.2} | |",
            k.payload_bytes,
            k.uds_us.p50,
            k.uds_us.p99,
            k.uds_us.max
        )?;
    }
    for (name, k) in [("RobotState", &r.robot_state), ("RgbdFrame", &r.rgbd_frame)] {
        crate::outln!(
            "\n{name}: producer send() p50 {:.2} us, p99 {:.2} us; loan and write p50 {:.1} us",
            k.send_us.p50,
            k.send_us.p99,
            k.loan_write_us.p50
        )?;
    }
    crate::outln!(
        "\n{} samples (RobotState), {} (RgbdFrame) per transport in blocks of {}; {} ({} CPUs, \
         kernel {}), {}, load {:.2} -> {:.2}",
        r.robot_state.iceoryx2_us.n,
        r.rgbd_frame.iceoryx2_us.n,
        r.block,
        r.machine.cpu,
        r.machine.cpus,
        r.machine.kernel,
        r.machine.scheduling,
        r.machine.loadavg_1m_at_start,
        r.machine.loadavg_1m_at_end
    )
}

fn read_trim(path: &str) -> String {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_owned())
        .unwrap_or_else(|_| "unknown".to_owned())
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown".to_owned())
}

fn loadavg() -> f64 {
    read_trim("/proc/loadavg")
        .split_whitespace()
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn zero_samples_is_refused_with_a_clear_message() {
        let err = run(&args(&["--samples", "0"])).unwrap_err();
        assert!(err.to_string().contains("at least 1"), "{err}");
        let err = run(&args(&["--frame-samples", "0"])).unwrap_err();
        assert!(err.to_string().contains("at least 1"), "{err}");
    }

    #[test]
    fn a_zero_block_is_refused() {
        let err = run(&args(&["--block", "0"])).unwrap_err();
        assert!(err.to_string().contains("--block"), "{err}");
    }

    #[test]
    fn legs_warm_up_both_transports_then_alternate_blocks_ending_with_a_short_one() {
        let (ice, sock) = (Transport::Iceoryx2, Transport::Socket);
        let leg = |transport, count, timed| Leg {
            transport,
            count,
            timed,
        };
        assert_eq!(
            legs(3, 45, 20),
            vec![
                leg(ice, 3, false),
                leg(sock, 3, false),
                leg(ice, 20, true),
                leg(sock, 20, true),
                leg(ice, 20, true),
                leg(sock, 20, true),
                leg(ice, 5, true),
                leg(sock, 5, true),
            ]
        );
        // No warm-up, one block larger than the run: one leg of each.
        assert_eq!(legs(0, 7, 100), vec![leg(ice, 7, true), leg(sock, 7, true)]);
    }

    #[test]
    fn a_non_numeric_sample_count_is_refused() {
        let err = run(&args(&["--samples", "many"])).unwrap_err();
        assert!(err.to_string().contains("--samples"), "{err}");
    }

    #[test]
    fn the_internal_peer_flags_are_refused_alone() {
        let err = run(&args(&["--peer", "rodyman/bench/x"])).unwrap_err();
        assert!(err.to_string().contains("go together"), "{err}");
    }

    #[test]
    fn a_consumer_without_a_producer_fails_naming_the_socket() {
        let path =
            std::env::temp_dir().join(format!("rodyman-no-such-{}.sock", std::process::id()));
        let err = run(&args(&[
            "--peer",
            "rodyman/bench/none",
            "--uds",
            path.to_str().unwrap(),
        ]))
        .unwrap_err();
        assert!(err.to_string().contains("cannot connect"), "{err}");
    }
}
