//! The counter sees this thread's allocations, exactly, and not another thread's.

use std::hint::black_box;

#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

#[test]
fn each_allocation_of_this_thread_is_counted_once() {
    let (_, n) = alloc_count::allocations_in(|| black_box(Box::new(black_box(7u64))));
    assert_eq!(n, 1);
    let (v, n) = alloc_count::allocations_in(|| {
        let mut v: Vec<u64> = black_box(Vec::with_capacity(1));
        v.extend([1, 2]); // past the capacity: one reallocation
        black_box(v)
    });
    assert_eq!((v.len(), n), (2, 2));
    let (_, n) = alloc_count::allocations_in(|| black_box(vec![0u8; 4096]));
    assert_eq!(n, 1, "zeroed allocations count too");
    let (x, n) = alloc_count::allocations_in(|| black_box(3u64) * 2);
    assert_eq!((x, n), (6, 0));
}

#[test]
fn nested_counts_add_up_and_outside_is_not_counted() {
    let (inner, outer) = alloc_count::allocations_in(|| {
        let _a = black_box(Box::new(1u32));
        let ((), inner) = alloc_count::allocations_in(|| {
            let _b = black_box(Box::new(2u32));
            let _c = black_box(Box::new(3u32));
        });
        inner
    });
    assert_eq!((inner, outer), (2, 3));
    // Allocating outside any count leaves the next count at zero.
    let _d = black_box(Box::new(4u32));
    let ((), n) = alloc_count::allocations_in(|| {});
    assert_eq!(n, 0);
}

#[test]
fn another_threads_allocations_are_not_counted() {
    let ((), n) = alloc_count::allocations_in(|| {
        std::thread::scope(|s| {
            // Spawning allocates on this thread (the thread's handle); joining does not. What the
            // other thread allocates, a thousand boxes, must not appear.
            let h = s.spawn(|| {
                let v: Vec<Box<u64>> = (0..1000).map(|i| black_box(Box::new(i))).collect();
                v.len()
            });
            assert_eq!(h.join().unwrap(), 1000);
        });
    });
    assert!(n < 1000, "{n} allocations: the other thread's were counted");
}
