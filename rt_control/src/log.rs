//! Logging from the 1 kHz thread without locks or allocation (DESIGN.md section 3).
//!
//! The real-time thread pushes small fixed-size [`LogRecord`]s into a single-producer
//! single-consumer ring allocated once at start; a non-real-time thread drains it and formats
//! the records to stderr. A full ring drops the record and counts it (reported in RtStats) rather
//! than blocking the loop.

use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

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

struct Ring {
    slots: Box<[UnsafeCell<LogRecord>]>,
    /// Next slot the producer writes (only the producer stores it).
    head: AtomicUsize,
    /// Next slot the consumer reads (only the consumer stores it).
    tail: AtomicUsize,
    dropped: AtomicU64,
}

// SAFETY: a slot is written only by the single producer while it is outside [tail, head) and
// read only by the single consumer while inside; the Release/Acquire pairs on head and tail order
// those accesses, so no slot is accessed from two threads at once.
unsafe impl Sync for Ring {}

/// Producer half, owned by the real-time thread.
#[derive(Debug)]
pub struct LogProducer {
    ring: Arc<Ring>,
}

/// Consumer half, owned by the draining thread.
#[derive(Debug)]
pub struct LogConsumer {
    ring: Arc<Ring>,
}

impl core::fmt::Debug for Ring {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Ring")
            .field("capacity", &self.slots.len())
            .finish()
    }
}

/// Allocates a ring of `capacity` records (rounded up to a power of two, at least 2).
pub fn log_ring(capacity: usize) -> (LogProducer, LogConsumer) {
    let cap = capacity.max(2).next_power_of_two();
    let slots: Box<[UnsafeCell<LogRecord>]> = (0..cap)
        .map(|_| UnsafeCell::new(LogRecord::EMPTY))
        .collect();
    let ring = Arc::new(Ring {
        slots,
        head: AtomicUsize::new(0),
        tail: AtomicUsize::new(0),
        dropped: AtomicU64::new(0),
    });
    (LogProducer { ring: ring.clone() }, LogConsumer { ring })
}

impl LogProducer {
    /// Pushes a record; drops and counts it when the ring is full. Wait-free, no allocation.
    pub fn push(&mut self, record: LogRecord) {
        let r = &*self.ring;
        let mask = r.slots.len() - 1;
        let head = r.head.load(Ordering::Relaxed);
        let tail = r.tail.load(Ordering::Acquire);
        if head.wrapping_sub(tail) > mask {
            r.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        // SAFETY: the slot at `head` is outside [tail, head), so the consumer does not read it
        // until the Release store below publishes it; we are the only producer.
        unsafe { *r.slots[head & mask].get() = record };
        r.head.store(head.wrapping_add(1), Ordering::Release);
    }

    /// Records dropped so far because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.ring.dropped.load(Ordering::Relaxed)
    }
}

impl LogConsumer {
    /// Pops the oldest record, if any.
    pub fn pop(&mut self) -> Option<LogRecord> {
        let r = &*self.ring;
        let mask = r.slots.len() - 1;
        let tail = r.tail.load(Ordering::Relaxed);
        let head = r.head.load(Ordering::Acquire);
        if tail == head {
            return None;
        }
        // SAFETY: the slot at `tail` is inside [tail, head): the producer finished writing it
        // (Acquire on head) and will not touch it until our Release store of tail below.
        let record = unsafe { *r.slots[tail & mask].get() };
        r.tail.store(tail.wrapping_add(1), Ordering::Release);
        Some(record)
    }

    /// Records dropped so far because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.ring.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(cycle: u64) -> LogRecord {
        LogRecord {
            cycle,
            ..LogRecord::EMPTY
        }
    }

    #[test]
    fn records_come_out_in_order_and_a_full_ring_drops_and_counts() {
        let (mut p, mut c) = log_ring(4);
        for i in 0..6 {
            p.push(rec(i));
        }
        assert_eq!(p.dropped(), 2);
        let got: Vec<u64> = std::iter::from_fn(|| c.pop()).map(|r| r.cycle).collect();
        assert_eq!(got, vec![0, 1, 2, 3]);
        assert_eq!(c.pop(), None);
    }

    #[test]
    fn a_producer_thread_and_a_consumer_thread_pass_every_record_once() {
        let (mut p, mut c) = log_ring(64);
        let n = 100_000u64;
        let t = std::thread::spawn(move || {
            let mut sent = 0;
            while sent < n {
                p.push(rec(sent));
                // Retry a dropped record: the test wants every record through.
                if p.dropped() > 0 {
                    p.ring.dropped.store(0, Ordering::Relaxed);
                    std::thread::yield_now();
                    continue;
                }
                sent += 1;
            }
        });
        let mut expected = 0;
        while expected < n {
            if let Some(r) = c.pop() {
                assert_eq!(r.cycle, expected);
                expected += 1;
            } else {
                std::thread::yield_now();
            }
        }
        t.join().unwrap();
    }
}
