//! Logging from the 1 kHz thread without locks or allocation (DESIGN.md section 3).
//!
//! The real-time thread pushes small fixed-size [`LogRecord`]s into a single-producer
//! single-consumer ring ([`crate::ring`]) allocated once at start; a non-real-time thread drains it and formats
//! the records to stderr. A full ring drops the record and counts it (reported in RtStats) rather
//! than blocking the loop.
//!
//! Formatting ([`LogRecord`]'s `Display`) happens only on the draining thread, never on the loop
//! thread, which only copies records into the ring.

use crate::ring::{ring, RingConsumer, RingProducer};
use ipc_schema::RtMode;

/// What a log record reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogEvent {
    /// Mode change: `a` = old mode code, `b` = new mode code.
    Mode,
    /// A fault was raised: `index` = joint or drive, `a` = fault code, `b` = detail.
    Fault,
    /// A deadline overrun: `a` = lateness in microseconds, `b` = consecutive overruns.
    Overrun,
    /// A ToolPath chunk refused: `a` = reason code (see `controller::PathRefusal`), `b` = first index.
    PathRefused,
    /// A new path started: `a` = path id, `b` = length in samples.
    PathStarted,
    /// A path was fully consumed: `a` = path id.
    PathDone,
    /// An operator command was applied: `a` = command code.
    Command,
    /// The joint step was scaled to respect limits: `a` = factor.
    Scaled,
}

/// One record: plain data, copied in and out of the ring.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRecord {
    /// Loop cycle.
    pub cycle: u64,
    /// CLOCK_MONOTONIC ns.
    pub time_ns: u64,
    /// What happened.
    pub event: LogEvent,
    /// Joint/drive index, or u32::MAX.
    pub index: u32,
    /// Event-specific value.
    pub a: f64,
    /// Event-specific value.
    pub b: f64,
}

impl LogRecord {
    #[cfg(test)]
    const EMPTY: LogRecord = LogRecord {
        cycle: 0,
        time_ns: 0,
        event: LogEvent::Mode,
        index: u32::MAX,
        a: 0.0,
        b: 0.0,
    };
}

/// A mode code carried in a record's `f64` field, printed by name: the operator's bring-up
/// checks read the log for `Holding` (docs/ROBOT.md), not for its wire code.
struct ModeName(f64);

impl core::fmt::Display for ModeName {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let code = self.0;
        let mode = (code.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&code))
            .then(|| RtMode::try_from(code as u32).ok())
            .flatten();
        match mode {
            Some(m) => write!(f, "{m:?}"),
            // Not a mode of this build: print the code rather than hide the record.
            None => write!(f, "mode code {code}"),
        }
    }
}

impl core::fmt::Display for LogRecord {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "cycle {} {:?}", self.cycle, self.event)?;
        if self.index != u32::MAX {
            write!(f, " index {}", self.index)?;
        }
        match self.event {
            LogEvent::Mode => write!(f, " {} -> {}", ModeName(self.a), ModeName(self.b)),
            _ => write!(f, " {} {}", self.a, self.b),
        }
    }
}

/// Producer half, owned by the real-time thread.
pub type LogProducer = RingProducer<LogRecord>;

/// Consumer half, owned by the draining thread.
pub type LogConsumer = RingConsumer<LogRecord>;

/// Allocates a ring of `capacity` records (rounded up to a power of two, at least 2).
pub fn log_ring(capacity: usize) -> (LogProducer, LogConsumer) {
    ring(capacity)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_come_out_in_order_and_a_full_ring_drops_and_counts() {
        let (mut p, mut c) = log_ring(4);
        for i in 0..6 {
            p.push(LogRecord {
                cycle: i,
                ..LogRecord::EMPTY
            });
        }
        assert_eq!(p.dropped(), 2);
        let got: Vec<u64> = std::iter::from_fn(|| c.pop()).map(|r| r.cycle).collect();
        assert_eq!(got, vec![0, 1, 2, 3]);
    }

    #[test]
    fn a_mode_record_prints_the_old_and_new_mode_by_name() {
        let r = LogRecord {
            cycle: 1461,
            a: 0.0,
            b: 1.0,
            ..LogRecord::EMPTY
        };
        assert_eq!(r.to_string(), "cycle 1461 Mode Init -> Holding");
        // Every mode by its wire code (ipc_schema's numbering), as the operator reads it.
        let names = [
            "Init", "Holding", "Tracking", "Stopping", "Fault", "Disabled",
        ];
        for (code, name) in names.iter().enumerate() {
            let r = LogRecord {
                cycle: 7,
                a: code as f64,
                b: 5.0,
                ..LogRecord::EMPTY
            };
            assert_eq!(r.to_string(), format!("cycle 7 Mode {name} -> Disabled"));
        }
    }

    #[test]
    fn a_mode_record_with_a_code_of_no_mode_prints_the_code() {
        let r = LogRecord {
            cycle: 3,
            a: 1.0,
            b: 42.0,
            ..LogRecord::EMPTY
        };
        assert_eq!(r.to_string(), "cycle 3 Mode Holding -> mode code 42");
        let r = LogRecord {
            a: 1.5,
            b: -1.0,
            ..LogRecord::EMPTY
        };
        assert_eq!(r.to_string(), "cycle 0 Mode mode code 1.5 -> mode code -1");
    }

    #[test]
    fn records_other_than_mode_changes_keep_their_two_numbers() {
        let r = LogRecord {
            cycle: 12,
            event: LogEvent::Fault,
            index: 5,
            a: 2.0,
            b: 0.0,
            ..LogRecord::EMPTY
        };
        assert_eq!(r.to_string(), "cycle 12 Fault index 5 2 0");
    }
}
