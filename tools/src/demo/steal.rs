//! Time the hypervisor took from a CPU of this guest ("steal", the 8th field of a `cpuN` line
//! of `/proc/stat`, in USER_HZ ticks), over a demo run.
//!
//! Why the demo measures it: on a virtual machine the 1 kHz loop's CPU is now and then not run
//! by the host at all. A 5 ms steal makes about five consecutive cycles late however the guest
//! schedules them, and nothing in the stack can prevent it; the demo's check must tell those
//! missed deadlines from ones the stack causes. In one run on this 2-core VM (2026-12-20) the
//! reserved CPU lost 830 ms in 24.7 s to the host and the loop missed 301 deadlines.

use std::path::Path;

/// Why `/proc/stat` could not give a CPU's steal time.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StealError {
    /// The file could not be read.
    #[error("cannot read {path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// The OS error.
        reason: String,
    },
    /// No line for the CPU.
    #[error("/proc/stat has no `cpu{cpu}` line")]
    NoCpu {
        /// The CPU asked for.
        cpu: usize,
    },
    /// The CPU's line has no steal field or a field that is not a number.
    #[error("/proc/stat line `{line}`: no numeric steal field (the 8th after the name)")]
    BadLine {
        /// The line as read.
        line: String,
    },
}

/// Steal ticks of `cpu` in the text of `/proc/stat`.
pub fn parse_steal_ticks(stat: &str, cpu: usize) -> Result<u64, StealError> {
    let name = format!("cpu{cpu}");
    let line = stat
        .lines()
        .find(|l| l.split_whitespace().next() == Some(name.as_str()))
        .ok_or(StealError::NoCpu { cpu })?;
    line.split_whitespace()
        .nth(8)
        .and_then(|f| f.parse::<u64>().ok())
        .ok_or_else(|| StealError::BadLine {
            line: line.chars().take(120).collect(),
        })
}

/// USER_HZ, the unit of `/proc/stat` (100 on every Linux port but a few; asked, not assumed).
pub fn ticks_per_second() -> f64 {
    // SAFETY: sysconf has no preconditions; it returns -1 for an unknown name.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if hz > 0 {
        hz as f64
    } else {
        100.0
    }
}

/// A CPU's steal counter read at the start of a run.
#[derive(Debug, Clone)]
pub struct StealClock {
    cpu: usize,
    start_ticks: u64,
    ticks_per_s: f64,
}

fn read(path: &Path) -> Result<String, StealError> {
    std::fs::read_to_string(path).map_err(|e| StealError::Read {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

impl StealClock {
    /// Starts counting on `cpu` from `/proc/stat`.
    pub fn start(cpu: usize) -> Result<Self, StealError> {
        Self::start_from(Path::new("/proc/stat"), cpu)
    }

    /// Starts counting on `cpu` from a stat file at `path`.
    pub fn start_from(path: &Path, cpu: usize) -> Result<Self, StealError> {
        let start_ticks = parse_steal_ticks(&read(path)?, cpu)?;
        Ok(StealClock {
            cpu,
            start_ticks,
            ticks_per_s: ticks_per_second(),
        })
    }

    /// Milliseconds stolen from the CPU since the start, by `/proc/stat`.
    pub fn elapsed_ms(&self) -> Result<f64, StealError> {
        self.elapsed_ms_from(Path::new("/proc/stat"))
    }

    /// Milliseconds stolen since the start, by a stat file at `path`. A counter that went back
    /// (another file, a CPU hot-plugged) reads as zero rather than as a negative time.
    pub fn elapsed_ms_from(&self, path: &Path) -> Result<f64, StealError> {
        let now = parse_steal_ticks(&read(path)?, self.cpu)?;
        Ok(now.saturating_sub(self.start_ticks) as f64 * 1e3 / self.ticks_per_s)
    }
}

/// A steal figure for people: `"830 ms"`, or `"not measured"`.
pub fn fmt_ms(ms: Option<f64>) -> String {
    ms.map(|ms| format!("{ms:.0} ms"))
        .unwrap_or_else(|| "not measured".into())
}

/// Missed deadlines the check tolerates in a run of `cycles` 1 kHz cycles: 1 % of them (an
/// empty loop on this VM misses 0.3 %), plus one per millisecond the host took from the loop's
/// CPU. The steal allowance is a bound, not a fit: a stall of d ms delays at most about d
/// cycles past their deadlines.
pub fn allowed_missed_deadlines(cycles: f64, rt_cpu_steal_ms: Option<f64>) -> f64 {
    1e-2 * cycles + rt_cpu_steal_ms.unwrap_or(0.0).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAT: &str = "cpu  136869 1086 28810 55646 1315 0 207 3445 0 0\n\
        cpu0 70000 500 14000 27000 600 0 100 1200 0 0\n\
        cpu1 66869 586 14810 28646 715 0 107 2245 0 0\n\
        intr 123 4 5\n";

    #[test]
    fn the_steal_field_of_the_named_cpu_is_read_not_the_total() {
        assert_eq!(parse_steal_ticks(STAT, 0).unwrap(), 1200);
        assert_eq!(parse_steal_ticks(STAT, 1).unwrap(), 2245);
    }

    #[test]
    fn a_missing_cpu_or_a_short_or_garbled_line_is_refused_by_name() {
        assert_eq!(
            parse_steal_ticks(STAT, 7),
            Err(StealError::NoCpu { cpu: 7 })
        );
        // Kernels before 2.6.11 had no steal field.
        let e = parse_steal_ticks("cpu0 1 2 3 4 5 6 7\n", 0).unwrap_err();
        assert!(e.to_string().contains("cpu0 1 2 3"), "{e}");
        let e = parse_steal_ticks("cpu0 1 2 3 4 5 6 7 x 0 0\n", 0).unwrap_err();
        assert!(matches!(e, StealError::BadLine { .. }), "{e}");
        assert!(parse_steal_ticks("", 0).is_err());
        // `cpu1` must not match `cpu10`.
        assert_eq!(
            parse_steal_ticks("cpu10 1 2 3 4 5 6 7 99 0 0\n", 1),
            Err(StealError::NoCpu { cpu: 1 })
        );
    }

    #[test]
    fn the_clock_counts_the_ticks_between_two_reads_in_milliseconds() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("stat");
        std::fs::write(&p, STAT).unwrap();
        let c = StealClock::start_from(&p, 1).unwrap();
        std::fs::write(&p, STAT.replace(" 2245 ", " 2328 ")).unwrap();
        let hz = ticks_per_second();
        let ms = c.elapsed_ms_from(&p).unwrap();
        assert!((ms - 83.0 * 1e3 / hz).abs() < 1e-9, "{ms}");
        // A counter that went back is not a negative steal.
        std::fs::write(&p, STAT.replace(" 2245 ", " 2000 ")).unwrap();
        assert_eq!(c.elapsed_ms_from(&p).unwrap(), 0.0);
        // An unreadable file is an error that names it.
        let e = c.elapsed_ms_from(&d.path().join("gone")).unwrap_err();
        assert!(e.to_string().contains("gone"), "{e}");
    }

    #[test]
    fn this_machine_reports_a_steal_counter_for_its_first_cpu() {
        // Linux has had the field since 2.6.11; a clock that starts and reads is what the demo
        // relies on.
        let c = StealClock::start(0).unwrap();
        assert!(c.elapsed_ms().unwrap() >= 0.0);
    }

    #[test]
    fn a_figure_reads_in_whole_milliseconds_or_says_it_was_not_measured() {
        assert_eq!(fmt_ms(Some(829.6)), "830 ms");
        assert_eq!(fmt_ms(None), "not measured");
    }

    #[test]
    fn the_allowance_is_one_percent_plus_a_cycle_per_stolen_millisecond() {
        assert!((allowed_missed_deadlines(24_731.0, None) - 247.31).abs() < 1e-9);
        assert!((allowed_missed_deadlines(24_731.0, Some(830.0)) - 1077.31).abs() < 1e-9);
        assert_eq!(allowed_missed_deadlines(1000.0, Some(-5.0)), 10.0);
    }
}
