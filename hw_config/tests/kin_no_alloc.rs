//! FK and Jacobian of a constructed chain never touch the heap: a counting global allocator
//! (this test binary only) sees zero allocations over many evaluations, as the 1 kHz CLIK needs.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use hw_config::kinematics::Chain;
use hw_config::model::{
    rodyman_urdf, BASE_LINK, CAMERA_OPTICAL_LINK, LEFT_GRASP_LINK, RIGHT_GRASP_LINK,
};
use nalgebra::{SMatrix, SVector};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn fk_and_jacobian_allocate_nothing_after_construction() {
    let robot = rodyman_urdf();
    let left = Chain::<9>::from_urdf(&robot, BASE_LINK, LEFT_GRASP_LINK).unwrap();
    let right = Chain::<9>::from_urdf(&robot, BASE_LINK, RIGHT_GRASP_LINK).unwrap();
    let neck = Chain::<4>::from_urdf(&robot, BASE_LINK, CAMERA_OPTICAL_LINK).unwrap();
    let mut jac = SMatrix::<f64, 6, 9>::zeros();
    let mut acc = 0.0;
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for i in 0..20_000 {
        let t = i as f64 * 1e-3;
        let q = SVector::<f64, 9>::from_fn(|k, _| (t + k as f64).sin());
        let (p, j) = left.fk_jacobian(&q);
        acc += p.translation.x + j[(0, 0)];
        acc += right.fk_jacobian_into(&q, &mut jac).translation.y + jac[(5, 8)];
        acc += right.fk(&q).translation.z + left.fk_matrix(&q).1.x;
        acc += neck
            .fk_jacobian(&SVector::<f64, 4>::from_fn(|k, _| (t * k as f64).cos()))
            .1[(3, 3)];
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(acc.is_finite());
    assert_eq!(
        after - before,
        0,
        "{} allocations in 20000 evaluations",
        after - before
    );
}
