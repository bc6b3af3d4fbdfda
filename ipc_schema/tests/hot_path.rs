//! What the 1 kHz loop may do through `ports` once the ports exist (DESIGN.md section 3):
//! receiving (polled, or latest-wins) allocates nothing; publishing allocates one small block per
//! sample inside iceoryx2 0.10 (measured here exactly, so that a change is noticed); and large
//! payloads are initialised in shared memory, not on the stack.
//!
//! A counting global allocator counts the heap allocations of the thread that asked for a count
//! and of no other: with a process-wide count, another thread's allocations (most likely the
//! test harness spawning the next test) once put 15 into `write_frame`'s figure in CI, and the
//! panic then poisoned the lock that serialised the other tests. The allocator is the
//! `alloc_count` crate's, shared with the other no-allocation tests.

use ipc_schema::frame::{loan_frame, write_frame, FrameImage};
use ipc_schema::ports;
use ipc_schema::{RgbdFrame, RobotState, ToolPath, MAX_IMAGE_PIXELS, SCHEMA_VERSION};

use alloc_count::allocations_in;

#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

fn unique(tag: &str) -> String {
    format!("rodyman/hot_path/{}/{tag}", std::process::id())
}

#[test]
fn ten_thousand_cycles_of_polled_and_latest_wins_receives_allocate_nothing() {
    let node = ports::open_node("hot_path_receive").unwrap();
    let states_name = unique("robot_state");
    let path_name = unique("tool_path");
    let state_sub = ports::subscriber::<RobotState>(&node, &states_name).unwrap();
    let state_pub = ports::publisher::<RobotState>(&node, &states_name).unwrap();
    let path_sub = ports::subscriber::<ToolPath>(&node, &path_name).unwrap();
    let path_pub = ports::publisher::<ToolPath>(&node, &path_name).unwrap();
    // Warm-up: the first send connects the ports (and maps memory), outside the count.
    for _ in 0..10 {
        ports::loan_default(&state_pub).unwrap().send().unwrap();
        ports::loan_default(&path_pub).unwrap().send().unwrap();
        ports::receive_latest(&state_sub).unwrap();
        while path_sub.receive().unwrap().is_some() {}
    }

    let mut receive_allocations = 0;
    let mut last_cycle = 0;
    let mut chunks = 0;
    for cycle in 0..10_000u64 {
        // The other processes' side, not counted: a state every cycle, a chunk every 250.
        let mut state = ports::loan_default(&state_pub).unwrap();
        state.payload_mut().cycle = cycle;
        state.send().unwrap();
        if cycle % 250 == 0 {
            let mut chunk = ports::loan_default(&path_pub).unwrap();
            chunk.payload_mut().first_index = cycle;
            chunk.send().unwrap();
        }
        // rt_control's (and the planner's) side: poll, read, release.
        let ((), n) = allocations_in(|| {
            if let Some(c) = path_sub.receive().unwrap() {
                chunks += usize::from(c.payload().first_index == cycle);
            }
            if let Some(latest) = ports::receive_latest(&state_sub).unwrap() {
                last_cycle = latest.payload().cycle;
            }
        });
        receive_allocations += n;
    }
    assert_eq!(last_cycle, 9_999, "the subscriber followed the stream");
    assert_eq!(chunks, 40, "every ToolPath chunk arrived");
    assert_eq!(receive_allocations, 0, "heap allocations while receiving");
}

#[test]
fn each_publish_costs_exactly_one_small_heap_block_in_iceoryx2_0_10() {
    // iceoryx2 0.10 keeps the state of every loaned sample in an `Rc` (SampleMutUninit::new ->
    // ChunkMutSharedState::new), so `loan_uninit`, `loan_default` and `send_copy` each allocate
    // one block, freed on send. rt_control therefore publishes from a non-RT thread
    // (rt_control::node::run_publisher). If an iceoryx2 upgrade removes the allocation this test
    // fails: then drop the caveat in ports.rs and the publisher thread may go.
    let node = ports::open_node("hot_path_publish").unwrap();
    let name = unique("publish");
    let subscriber = ports::subscriber::<RobotState>(&node, &name).unwrap();
    let publisher = ports::publisher::<RobotState>(&node, &name).unwrap();
    for _ in 0..10 {
        ports::loan_default(&publisher).unwrap().send().unwrap();
        ports::receive_latest(&subscriber).unwrap();
    }
    let mut publish_allocations = 0;
    for cycle in 0..10_000u64 {
        let ((), n) = allocations_in(|| {
            let mut state = ports::loan_default(&publisher).unwrap();
            state.payload_mut().cycle = cycle;
            state.send().unwrap();
        });
        publish_allocations += n;
        ports::receive_latest(&subscriber).unwrap();
    }
    assert_eq!(
        publish_allocations, 10_000,
        "allocations in 10,000 publishes"
    );
}

#[test]
fn a_frame_is_initialised_in_shared_memory_on_a_stack_smaller_than_the_frame() {
    // 4 MiB of stack cannot hold a 6.1 MB temporary: building the frame anywhere but in the
    // loaned chunk overflows it and aborts this test binary.
    let handle = std::thread::Builder::new()
        .stack_size(4 * 1024 * 1024)
        .spawn(|| {
            let node = ports::open_node("hot_path_stack").unwrap();
            let name = unique("rgbd_frame");
            let publisher = ports::publisher::<RgbdFrame>(&node, &name).unwrap();
            let subscriber = ports::subscriber::<RgbdFrame>(&node, &name).unwrap();
            let mut sample = ports::loan_default(&publisher).unwrap();
            let frame = sample.payload_mut();
            frame.depth_mm[MAX_IMAGE_PIXELS - 1] = 1234;
            sample.send().unwrap();
            let got = subscriber.receive().unwrap().expect("the frame was sent");
            (
                got.payload().version,
                got.payload().depth_mm[MAX_IMAGE_PIXELS - 1],
                got.payload().rgb[17],
            )
        })
        .unwrap();
    assert_eq!(handle.join().unwrap(), (SCHEMA_VERSION, 1234, 0));
}

#[test]
fn a_camera_frame_is_written_without_allocating_and_loaned_with_iceoryx2s_one_block() {
    let (w, h) = (1280u32, 960u32);
    let n = (w * h) as usize;
    let rgb: Vec<u8> = (0..n * 3).map(|i| i as u8).collect();
    let depth: Vec<u16> = (0..n).map(|i| i as u16).collect();
    let image = FrameImage {
        width: w,
        height: h,
        intrinsics: [0.0; 4],
        rgb: &rgb,
        depth_mm: Some(&depth),
    };
    let mut slot = Box::<RgbdFrame>::new_uninit();
    let (seq, allocations) = allocations_in(|| write_frame(&mut slot, &image, 7, 8).seq);
    assert_eq!(
        (seq, allocations),
        (7, 0),
        "(seq, heap allocations) of write_frame"
    );

    let node = ports::open_node("hot_path_frame").unwrap();
    let name = unique("camera_frame");
    let publisher = ports::publisher::<RgbdFrame>(&node, &name).unwrap();
    let subscriber = ports::subscriber::<RgbdFrame>(&node, &name).unwrap();
    for seq in 0..4u64 {
        let (sample, allocations) =
            allocations_in(|| loan_frame(&publisher, &image, seq, 100 + seq).unwrap());
        // The one block is iceoryx2's per-loan state (see the test above); the write adds none.
        assert_eq!(allocations, 1, "heap allocations of loan_frame");
        sample.send().unwrap();
        let got = subscriber.receive().unwrap().expect("the frame was sent");
        assert_eq!(got.payload().seq, seq);
    }
}
