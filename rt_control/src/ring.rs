//! A single-producer single-consumer ring of plain-data values, allocated once: how the 1 kHz
//! thread hands things to non-real-time threads without a lock, a system call or an allocation
//! (DESIGN.md section 3). The log records of [`crate::log`] and the messages that
//! [`crate::node`] publishes go through it.
//!
//! A full ring drops the value and counts it rather than blocking the producer.

use std::cell::UnsafeCell;
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

struct Ring<T> {
    slots: Box<[UnsafeCell<MaybeUninit<T>>]>,
    /// Next slot the producer writes (only the producer stores it).
    head: AtomicUsize,
    /// Next slot the consumer reads (only the consumer stores it).
    tail: AtomicUsize,
    dropped: AtomicU64,
}

// SAFETY: a slot is written only by the single producer while it is outside [tail, head) and
// read only by the single consumer while inside; the Release/Acquire pairs on head and tail order
// those accesses, so no slot is accessed from two threads at once. `T: Send` because values
// cross from the producer's thread to the consumer's.
unsafe impl<T: Send> Sync for Ring<T> {}

/// Producer half, owned by the real-time thread.
pub struct RingProducer<T> {
    ring: Arc<Ring<T>>,
}

/// Consumer half, owned by the draining thread.
pub struct RingConsumer<T> {
    ring: Arc<Ring<T>>,
}

impl<T> core::fmt::Debug for RingProducer<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RingProducer")
            .field("capacity", &self.ring.slots.len())
            .finish()
    }
}

impl<T> core::fmt::Debug for RingConsumer<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RingConsumer")
            .field("capacity", &self.ring.slots.len())
            .finish()
    }
}

/// Allocates a ring of `capacity` values (rounded up to a power of two, at least 2). The slots
/// are zeroed, so their pages are touched (and locked by `mlockall`) before the loop runs.
pub fn ring<T: Copy + Send>(capacity: usize) -> (RingProducer<T>, RingConsumer<T>) {
    let cap = capacity.max(2).next_power_of_two();
    let slots: Box<[UnsafeCell<MaybeUninit<T>>]> = (0..cap)
        .map(|_| UnsafeCell::new(MaybeUninit::zeroed()))
        .collect();
    let ring = Arc::new(Ring {
        slots,
        head: AtomicUsize::new(0),
        tail: AtomicUsize::new(0),
        dropped: AtomicU64::new(0),
    });
    (RingProducer { ring: ring.clone() }, RingConsumer { ring })
}

impl<T: Copy> RingProducer<T> {
    /// Pushes a value; drops and counts it when the ring is full (returning false). Wait-free,
    /// no allocation.
    pub fn push(&mut self, value: T) -> bool {
        let r = &*self.ring;
        let mask = r.slots.len() - 1;
        let head = r.head.load(Ordering::Relaxed);
        let tail = r.tail.load(Ordering::Acquire);
        if head.wrapping_sub(tail) > mask {
            r.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        // SAFETY: the slot at `head` is outside [tail, head), so the consumer does not read it
        // until the Release store below publishes it; we are the only producer.
        unsafe { (*r.slots[head & mask].get()).write(value) };
        r.head.store(head.wrapping_add(1), Ordering::Release);
        true
    }

    /// Values dropped so far because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.ring.dropped.load(Ordering::Relaxed)
    }

    /// Values pushed and not yet popped (the consumer may pop more meanwhile).
    pub fn queued(&self) -> usize {
        let r = &*self.ring;
        r.head
            .load(Ordering::Relaxed)
            .wrapping_sub(r.tail.load(Ordering::Acquire))
    }
}

impl<T: Copy> RingConsumer<T> {
    /// Pops the oldest value, if any.
    pub fn pop(&mut self) -> Option<T> {
        let r = &*self.ring;
        let mask = r.slots.len() - 1;
        let tail = r.tail.load(Ordering::Relaxed);
        let head = r.head.load(Ordering::Acquire);
        if tail == head {
            return None;
        }
        // SAFETY: the slot at `tail` is inside [tail, head): the producer finished writing it
        // (Acquire on head) and will not touch it until our Release store of tail below.
        let value = unsafe { (*r.slots[tail & mask].get()).assume_init() };
        r.tail.store(tail.wrapping_add(1), Ordering::Release);
        Some(value)
    }

    /// Values dropped so far because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.ring.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_come_out_in_order_and_a_full_ring_drops_and_counts() {
        let (mut p, mut c) = ring::<u64>(4);
        let pushed: Vec<bool> = (0..6).map(|i| p.push(i)).collect();
        assert_eq!(pushed, [true, true, true, true, false, false]);
        assert_eq!((p.dropped(), c.dropped()), (2, 2));
        assert_eq!(p.queued(), 4);
        let got: Vec<u64> = std::iter::from_fn(|| c.pop()).collect();
        assert_eq!(got, vec![0, 1, 2, 3]);
        assert_eq!(c.pop(), None);
        assert_eq!(p.queued(), 0);
        // Room again once drained, across the wrap of the indices.
        for i in 10..14 {
            assert!(p.push(i));
        }
        assert_eq!(
            std::iter::from_fn(|| c.pop()).collect::<Vec<_>>(),
            [10, 11, 12, 13]
        );
    }

    #[test]
    fn a_producer_thread_and_a_consumer_thread_pass_every_value_once_in_order() {
        // Large values (a RobotState is about 700 bytes): a torn read would show as a mismatch.
        let (mut p, mut c) = ring::<[u64; 90]>(64);
        let n = 100_000u64;
        let t = std::thread::spawn(move || {
            let mut sent = 0;
            while sent < n {
                if p.push([sent; 90]) {
                    sent += 1;
                } else {
                    std::thread::yield_now(); // full: the test wants every value through
                }
            }
        });
        let mut expected = 0;
        while expected < n {
            match c.pop() {
                Some(v) => {
                    assert!(
                        v.iter().all(|x| *x == expected),
                        "torn or out of order at {expected}"
                    );
                    expected += 1;
                }
                None => std::thread::yield_now(),
            }
        }
        t.join().unwrap();
    }
}
