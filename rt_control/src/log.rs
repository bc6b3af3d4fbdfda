//! Logging from the 1 kHz thread without locks or allocation (DESIGN.md section 3).
//!
//! The real-time thread pushes small fixed-size [`LogRecord`]s into a single-producer
//! single-consumer ring ([`crate::ring`]) allocated once at start; a non-real-time thread drains it and formats
//! the records to stderr. A full ring drops the record and counts it (reported in RtStats) rather
//! than blocking the loop.

use crate::ring::{ring, RingConsumer, RingProducer};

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

impl core::fmt::Display for LogRecord {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "cycle {} {:?}", self.cycle, self.event)?;
        if self.index != u32::MAX {
            write!(f, " index {}", self.index)?;
        }
        write!(f, " {} {}", self.a, self.b)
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
}
