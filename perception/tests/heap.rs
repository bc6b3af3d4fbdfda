//! `perception::keep_heap`: after it, allocating and freeing frame-sized buffers (what OpenCV
//! does with its temporaries on every frame) no longer faults pages in each time.

fn minor_faults() -> i64 {
    // SAFETY: rusage is plain data; all-zero is a valid value.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage fills the struct it is given; RUSAGE_THREAD counts this thread only, so
    // other tests of this binary do not disturb the count.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) };
    assert_eq!(rc, 0);
    u.ru_minflt
}

/// Allocates `bytes`, touches every page, frees it; `n` times.
fn churn(bytes: usize, n: usize) {
    for _ in 0..n {
        let mut v = vec![0u8; bytes];
        for i in (0..bytes).step_by(4096) {
            v[i] = 1;
        }
        std::hint::black_box(&v);
    }
}

#[test]
fn with_the_heap_kept_frame_sized_buffers_stop_faulting_pages_in() {
    const BYTES: usize = 4 << 20; // a 1280x960 RGB frame is 3.7 MB
    const ROUNDS: usize = 20;
    // glibc's default: blocks this large are mmapped and unmapped every time.
    let before = minor_faults();
    churn(BYTES, ROUNDS);
    let default_faults = minor_faults() - before;
    assert!(perception::keep_heap(), "glibc refused the settings");
    churn(BYTES, 1); // the heap grows once to the high-water mark
    let before = minor_faults();
    churn(BYTES, ROUNDS);
    let kept_faults = minor_faults() - before;
    let pages = (BYTES / 4096 * ROUNDS) as i64;
    eprintln!("{ROUNDS} x {BYTES} B: {default_faults} faults by default, {kept_faults} with the heap kept ({pages} pages touched)");
    // By default every round maps fresh memory (about 100 faults a round here: the kernel backs
    // part of it with huge pages); kept, the rounds reuse the heap.
    assert!(
        default_faults >= 10 * ROUNDS as i64,
        "the default did not fault: {default_faults}"
    );
    assert!(
        kept_faults <= 2,
        "still faulting: {kept_faults} of {pages} pages"
    );
}
