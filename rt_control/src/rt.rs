//! Real-time thread set-up and the absolute-time period schedule (DESIGN.md section 3).
//!
//! [`prepare_thread`] is called once by the loop thread before its first cycle: lock memory,
//! prefault the stack, SCHED_FIFO at the configured priority, optional CPU affinity. Each of
//! these may be refused by the system (no CAP_SYS_NICE, RLIMIT_MEMLOCK): the loop then runs
//! best-effort and the returned [`RtSetupReport`] says what was refused, so the caller can warn.
//!
//! [`Ticker`] sleeps with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` to the next point of
//! an absolute schedule `start + k * period`: wake-up errors do not accumulate (a relative sleep
//! would drift by the lateness of every cycle), and it counts overruns.

use std::io;

/// Bytes of stack touched by [`prefault_stack`]: more than the loop ever uses (the CLIK step
/// needs a few kB), so that no page fault happens in a cycle.
pub const PREFAULT_STACK_BYTES: usize = 256 * 1024;

/// What to ask of the system for the loop thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority (1..=99); `None` keeps the default scheduler.
    pub priority: Option<i32>,
    /// CPU to pin the thread to.
    pub cpu: Option<usize>,
    /// Lock memory ([`lock_memory`]: current pages now, future ones as they are touched).
    pub lock_memory: bool,
}

/// What the system granted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtSetupReport {
    /// Memory locked.
    pub memory_locked: bool,
    /// Running SCHED_FIFO.
    pub fifo: bool,
    /// Pinned to the requested CPU.
    pub pinned: bool,
    /// One line per refused request, for the caller to print (never fatal).
    pub warnings: Vec<String>,
}

/// Locks the current pages in RAM (populating them now, before the first cycle) and every
/// future mapping page by page as it is first touched.
///
/// Not `MCL_CURRENT | MCL_FUTURE` in one call: with plain `MCL_FUTURE` the kernel populates a
/// new mapping in full inside the `mmap` that creates it, and the loop thread maps memory after
/// its first cycle whenever a peer joins: iceoryx2 maps a new publisher's data segment in the
/// first `receive` after that publisher appears. The ToolPath segment is about 1.9 MB (27 kB
/// samples times 16-deep buffers for 4 subscribers); populating it took one 2.3 ms cycle in the
/// demo (the input poll, measured with `LoopSummary::worst_inputs`) and cost the one missed
/// deadline of otherwise clean runs. With `MCL_ONFAULT` the loop faults in only the pages of the
/// samples it reads (a few minor faults of a few microseconds), and they stay locked.
pub fn lock_memory() -> io::Result<()> {
    let lock = |flags| {
        // SAFETY: mlockall has no memory-safety preconditions.
        if unsafe { libc::mlockall(flags) } == 0 {
            Ok(())
        } else {
            Err(io::Error::last_os_error())
        }
    };
    lock(libc::MCL_CURRENT)?;
    // Future mappings only (no MCL_CURRENT: the current ones stay locked and populated).
    // Kernels before 4.4 do not know MCL_ONFAULT (EINVAL): lock future mappings in full there.
    lock(libc::MCL_FUTURE | libc::MCL_ONFAULT).or_else(|e| {
        if e.raw_os_error() == Some(libc::EINVAL) {
            lock(libc::MCL_CURRENT | libc::MCL_FUTURE)
        } else {
            Err(e)
        }
    })
}

/// Touches [`PREFAULT_STACK_BYTES`] of the calling thread's stack, so that its pages are mapped
/// (and, after `mlockall`, locked) before the first cycle.
#[inline(never)]
pub fn prefault_stack() {
    let mut buf = [0u8; PREFAULT_STACK_BYTES];
    // Volatile writes one per page: the optimiser may not drop them.
    for i in (0..PREFAULT_STACK_BYTES).step_by(4096) {
        // SAFETY: `i` is in bounds of `buf`, a live local array.
        unsafe { core::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
    }
    core::hint::black_box(&buf);
}

/// Switches the calling thread to SCHED_FIFO at `priority`.
pub fn set_fifo(priority: i32) -> io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pthread_self() is the calling thread.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::from_raw_os_error(rc))
    }
}

/// Pins the calling thread to `cpu`.
pub fn set_affinity(cpu: usize) -> io::Result<()> {
    restrict_to(&[cpu])
}

/// CPUs the calling thread may run on.
pub fn allowed_cpus() -> io::Result<Vec<usize>> {
    // SAFETY: cpu_set_t is plain data; all-zero is the empty set.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    // SAFETY: `set` is a valid cpu_set_t of the size passed; pid 0 is the calling thread.
    let rc =
        unsafe { libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: every index is below CPU_SETSIZE and `set` is a valid cpu_set_t.
    Ok((0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect())
}

/// Restricts the calling thread (and the threads and processes it starts from now on, which
/// inherit the mask) to `cpus`.
pub fn restrict_to(cpus: &[usize]) -> io::Result<()> {
    // SAFETY: cpu_set_t is plain data; all-zero is the empty set.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    for &c in cpus {
        if c >= libc::CPU_SETSIZE as usize {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("cpu {c} is beyond CPU_SETSIZE"),
            ));
        }
        // SAFETY: `c` < CPU_SETSIZE was checked; `set` is a valid cpu_set_t.
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    // SAFETY: `set` is a valid cpu_set_t of the size passed; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Whether the calling thread runs SCHED_FIFO.
pub fn is_fifo() -> bool {
    // SAFETY: sched_getscheduler has no preconditions; 0 is the calling thread.
    unsafe { libc::sched_getscheduler(0) == libc::SCHED_FIFO }
}

/// Prepares the calling thread for the loop; never fails, refusals become warnings.
pub fn prepare_thread(request: &RtRequest) -> RtSetupReport {
    let mut report = RtSetupReport::default();
    if request.lock_memory {
        match lock_memory() {
            Ok(()) => report.memory_locked = true,
            Err(e) => report.warnings.push(format!(
                "mlockall refused ({e}): page faults may delay cycles"
            )),
        }
    }
    prefault_stack();
    if let Some(cpu) = request.cpu {
        match set_affinity(cpu) {
            Ok(()) => report.pinned = true,
            Err(e) => report
                .warnings
                .push(format!("cannot pin the loop to cpu {cpu} ({e})")),
        }
    }
    if let Some(prio) = request.priority {
        match set_fifo(prio) {
            Ok(()) => report.fifo = true,
            Err(e) => report.warnings.push(format!(
                "SCHED_FIFO priority {prio} refused ({e}): running with the default scheduler, \
                 timing is best-effort"
            )),
        }
    }
    report
}

const NS_PER_S: u64 = 1_000_000_000;

fn now_ns() -> u64 {
    ipc_schema::monotonic_ns()
}

fn to_timespec(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / NS_PER_S) as libc::time_t,
        tv_nsec: (ns % NS_PER_S) as libc::c_long,
    }
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute), retrying on signals.
pub fn sleep_until(deadline_ns: u64) {
    let ts = to_timespec(deadline_ns);
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// One wake-up of the [`Ticker`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wakeup {
    /// Scheduled start of this cycle (CLOCK_MONOTONIC ns).
    pub scheduled_ns: u64,
    /// When the thread actually woke.
    pub now_ns: u64,
    /// `now_ns - scheduled_ns`: the wake-up jitter.
    pub lateness_ns: u64,
    /// Whole periods skipped because the previous cycle ran past them.
    pub skipped: u64,
}

/// An absolute 1 kHz (or any period) schedule with overrun accounting.
#[derive(Debug, Clone)]
pub struct Ticker {
    period_ns: u64,
    next_ns: u64,
    overruns: u64,
    consecutive: u64,
    max_consecutive: u64,
    skipped: u64,
}

impl Ticker {
    /// A schedule whose first cycle starts one period from now.
    pub fn new(period_ns: u64) -> Self {
        Ticker::starting_at(now_ns() + period_ns, period_ns)
    }

    /// A schedule whose first cycle starts at `start_ns`.
    pub fn starting_at(start_ns: u64, period_ns: u64) -> Self {
        Ticker {
            period_ns: period_ns.max(1),
            next_ns: start_ns,
            overruns: 0,
            consecutive: 0,
            max_consecutive: 0,
            skipped: 0,
        }
    }

    /// The period.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Sleeps to the next scheduled start and returns the wake-up. When the previous cycle ran
    /// past one or more whole periods, those starts are skipped (phase is kept, no burst of
    /// catch-up cycles) and counted.
    pub fn wait(&mut self) -> Wakeup {
        let before = now_ns();
        let mut skipped = 0;
        if before > self.next_ns + self.period_ns {
            skipped = (before - self.next_ns) / self.period_ns;
            self.next_ns += skipped * self.period_ns;
            self.skipped += skipped;
        }
        sleep_until(self.next_ns);
        let now = now_ns();
        let scheduled = self.next_ns;
        self.next_ns += self.period_ns;
        Wakeup {
            scheduled_ns: scheduled,
            now_ns: now,
            lateness_ns: now.saturating_sub(scheduled),
            skipped,
        }
    }

    /// Ends a cycle: an overrun when the work finished after the next scheduled start. Returns
    /// the current run of consecutive overruns (0 when this cycle was on time).
    pub fn finish_cycle(&mut self) -> u64 {
        self.finish_cycle_at(now_ns())
    }

    /// [`Ticker::finish_cycle`] with the end time given (for tests and replay).
    pub fn finish_cycle_at(&mut self, end_ns: u64) -> u64 {
        if end_ns > self.next_ns {
            self.overruns += 1;
            self.consecutive += 1;
            self.max_consecutive = self.max_consecutive.max(self.consecutive);
        } else {
            self.consecutive = 0;
        }
        self.consecutive
    }

    /// Overruns since start.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Longest run of consecutive overruns since start.
    pub fn max_consecutive_overruns(&self) -> u64 {
        self.max_consecutive
    }

    /// Scheduled starts skipped since start.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_is_absolute_so_a_late_cycle_does_not_shift_the_next_ones() {
        let period = 50_000_000;
        let start = now_ns() + period;
        let mut t = Ticker::starting_at(start, period);
        let w0 = t.wait();
        assert_eq!(w0.scheduled_ns, start);
        // Waste half a period: the next start stays on the grid.
        std::thread::sleep(std::time::Duration::from_millis(10));
        let w1 = t.wait();
        assert_eq!(w1.scheduled_ns, start + period);
        assert!(w1.now_ns >= w1.scheduled_ns);
    }

    #[test]
    fn a_cycle_ending_after_the_next_start_counts_as_an_overrun_and_runs_are_tracked() {
        let mut t = Ticker::starting_at(1_000, 1_000);
        // Pretend the cycle that started at 1000 ran; next start is 1000 before wait().
        t.next_ns = 2_000;
        assert_eq!(t.finish_cycle_at(1_500), 0);
        assert_eq!(t.finish_cycle_at(2_500), 1);
        assert_eq!(t.finish_cycle_at(2_600), 2);
        assert_eq!(t.finish_cycle_at(1_900), 0);
        assert_eq!((t.overruns(), t.max_consecutive_overruns()), (2, 2));
    }

    #[test]
    fn missed_periods_are_skipped_and_counted_instead_of_replayed() {
        let period = 1_000_000;
        let start = now_ns();
        let mut t = Ticker::starting_at(start, period);
        std::thread::sleep(std::time::Duration::from_millis(5));
        let w = t.wait();
        assert!(w.skipped >= 4, "{w:?}");
        assert_eq!(w.scheduled_ns, start + w.skipped * period);
        assert_eq!(t.skipped(), w.skipped);
    }

    #[test]
    fn thread_preparation_never_fails_and_explains_what_was_refused() {
        let report = std::thread::spawn(|| {
            prepare_thread(&RtRequest {
                priority: Some(10),
                cpu: Some(100_000),
                lock_memory: false,
            })
        })
        .join()
        .unwrap();
        assert!(!report.pinned);
        assert!(report.warnings.iter().any(|w| w.contains("cpu 100000")));
        // FIFO may or may not be permitted here; either way the report is consistent.
        assert_eq!(
            report.fifo,
            !report.warnings.iter().any(|w| w.contains("SCHED_FIFO"))
        );
    }

    /// Resident pages of `len` bytes at `addr`, by mincore(2).
    fn resident_pages(addr: *mut libc::c_void, len: usize) -> usize {
        let mut vec = vec![0u8; len.div_ceil(4096)];
        // SAFETY: addr/len is one live mapping; vec has one byte per page.
        let rc = unsafe { libc::mincore(addr, len, vec.as_mut_ptr()) };
        assert_eq!(rc, 0, "{}", io::Error::last_os_error());
        vec.iter().filter(|&&b| b & 1 == 1).count()
    }

    /// Set in the child process the locking test runs in.
    const LOCK_CHILD: &str = "RT_CONTROL_LOCK_TEST_CHILD";

    #[test]
    fn memory_mapped_after_locking_is_locked_as_touched_not_populated_at_once() {
        // mlockall holds for the whole process and is never undone: run in a child (this test
        // binary again, this test only) so that the other tests of the binary run unlocked.
        if std::env::var_os(LOCK_CHILD).is_none() {
            let out = std::process::Command::new(std::env::current_exe().unwrap())
                .args([
                    "--exact",
                    "rt::tests::memory_mapped_after_locking_is_locked_as_touched_not_populated_at_once",
                    "--nocapture",
                    "--test-threads=1",
                ])
                .env(LOCK_CHILD, "1")
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&out.stdout).into_owned()
                + &String::from_utf8_lossy(&out.stderr);
            assert!(out.status.success(), "the locking test failed:\n{text}");
            assert!(text.contains("1 passed"), "the child ran no test:\n{text}");
            return;
        }
        // Where mlockall is refused (no CAP_IPC_LOCK, small RLIMIT_MEMLOCK) there is nothing
        // to check: the loop then runs unlocked and says so.
        if lock_memory().is_err() {
            eprintln!("mlockall refused here: skipped");
            return;
        }
        let len = 8 << 20;
        // SAFETY: a fresh private anonymous mapping, unmapped below.
        let addr = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        assert_ne!(addr, libc::MAP_FAILED);
        // Plain MCL_FUTURE would have made all 2048 pages resident inside mmap (the stall this
        // avoids); on-fault locking leaves them for the first touch.
        let before = resident_pages(addr, len);
        // SAFETY: in bounds of the mapping.
        unsafe { core::ptr::write_volatile(addr.cast::<u8>().add(5 * 4096), 1) };
        let after = resident_pages(addr, len);
        // SAFETY: addr/len is the mapping made above.
        unsafe { libc::munmap(addr, len) };
        assert!(
            before < 16,
            "{before} of 2048 pages resident right after mmap"
        );
        assert!(
            after > before,
            "the touched page is resident ({before} -> {after})"
        );
    }
}
