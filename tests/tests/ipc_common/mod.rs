//! Shared by the cross-process IPC tests: spawning the `ipc_peer` helper, waiting for it, and a
//! small seeded generator for payload contents.

#![allow(dead_code)] // each test binary uses a subset

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

/// How long a test waits for the peer before failing (generous: the machine is shared).
pub const PATIENCE: Duration = Duration::from_secs(60);

/// A running `ipc_peer`; killed on drop so that a failing test leaves no process behind.
pub struct Peer {
    pub child: Child,
    pub stdout: BufReader<ChildStdout>,
}

impl Peer {
    /// Starts `ipc_peer ARGS` and waits for its `ready` line.
    pub fn start(args: &[&str]) -> Peer {
        let mut child = Command::new(env!("CARGO_BIN_EXE_ipc_peer"))
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("ipc_peer starts");
        let stdout = BufReader::new(child.stdout.take().expect("stdout is piped"));
        // A peer that hangs before `ready` would block read_line for ever: after PATIENCE a
        // watchdog kills it, read_line sees the end of the pipe and the assert says so.
        let ready = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let watchdog = {
            let (ready, pid) = (ready.clone(), child.id() as libc::pid_t);
            std::thread::spawn(move || {
                let t0 = Instant::now();
                while t0.elapsed() < PATIENCE {
                    if ready.load(std::sync::atomic::Ordering::SeqCst) {
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
                // SAFETY: kill(2) on our own child's pid, not yet reaped (Peer owns the Child).
                unsafe { libc::kill(pid, libc::SIGKILL) };
            })
        };
        let mut peer = Peer { child, stdout };
        let mut line = String::new();
        let read = peer.stdout.read_line(&mut line);
        ready.store(true, std::sync::atomic::Ordering::SeqCst);
        watchdog.join().expect("the watchdog does not panic");
        read.expect("ipc_peer stdout is readable");
        assert_eq!(
            line.trim(),
            "ready",
            "ipc_peer {args:?} did not come up within {PATIENCE:?}"
        );
        peer
    }

    /// Process id.
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Closes stdin (the peer's signal to stop) and waits for a successful exit.
    pub fn finish(mut self) {
        drop(self.child.stdin.take());
        let status = self.child.wait().expect("ipc_peer can be waited for");
        assert!(status.success(), "ipc_peer exited with {status}");
    }

    /// SIGKILL: the process gets no chance to clean up anything.
    pub fn kill(mut self) {
        self.child.kill().expect("ipc_peer can be killed");
        self.child.wait().expect("ipc_peer can be reaped");
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        // Already reaped on the normal paths; this catches a panicking test.
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Polls `f` every 100 us until it returns `Some`, or panics after [`PATIENCE`] naming `what`.
pub fn wait_for<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < PATIENCE, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_micros(100));
    }
}

/// SplitMix64: deterministic, seedable contents for payload fields.
pub struct Rng(pub u64);

impl Rng {
    pub fn u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn u32(&mut self) -> u32 {
        (self.u64() >> 32) as u32
    }
    pub fn u8(&mut self) -> u8 {
        (self.u64() >> 56) as u8
    }
    /// A finite value in [-10, 10).
    pub fn f64(&mut self) -> f64 {
        (self.u64() >> 11) as f64 / (1u64 << 53) as f64 * 20.0 - 10.0
    }
    pub fn fill_f64(&mut self, v: &mut [f64]) {
        v.iter_mut().for_each(|x| *x = self.f64());
    }
    /// One of `codes`.
    pub fn pick(&mut self, codes: &[u32]) -> u32 {
        codes[(self.u64() % codes.len() as u64) as usize]
    }
}

/// Unique service prefix of one test in one process.
pub fn prefix(test: &str) -> String {
    format!("rodyman/test/{}/{test}", std::process::id())
}
