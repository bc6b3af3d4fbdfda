//! FK and Jacobian of a constructed chain never touch the heap: a counting global allocator
//! (this test binary only) sees zero allocations over many evaluations, as the 1 kHz CLIK needs.

use hw_config::kinematics::Chain;
use hw_config::model::{
    rodyman_urdf, BASE_LINK, CAMERA_OPTICAL_LINK, LEFT_GRASP_LINK, RIGHT_GRASP_LINK,
};
use nalgebra::{SMatrix, SVector};

// Counts this thread's allocations only: a process-wide count once saw 4 of the test harness's
// in CI (see the alloc_count crate).
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

#[test]
fn fk_and_jacobian_allocate_nothing_after_construction() {
    let robot = rodyman_urdf();
    let left = Chain::<9>::from_urdf(&robot, BASE_LINK, LEFT_GRASP_LINK).unwrap();
    let right = Chain::<9>::from_urdf(&robot, BASE_LINK, RIGHT_GRASP_LINK).unwrap();
    let neck = Chain::<4>::from_urdf(&robot, BASE_LINK, CAMERA_OPTICAL_LINK).unwrap();
    let mut jac = SMatrix::<f64, 6, 9>::zeros();
    let mut acc = 0.0;
    let ((), allocations) = alloc_count::allocations_in(|| {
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
    });
    assert!(acc.is_finite());
    assert_eq!(
        allocations, 0,
        "{allocations} allocations in 20000 evaluations"
    );
}
