//! FK + Jacobian of the torso + left arm chain (9 joints, base_link -> hand_left_grasp_link), ours
//! (`hw_config::kinematics::Chain<9>`, fixed-size, allocation-free) against the `k` crate
//! (`k::SerialChain` + `k::jacobian`) in the same run. Goal (issue 2): at least 3x faster than `k`.
//! Zero allocations is proven by `hw_config/tests/kin_no_alloc.rs`.
//!
//! Criterion reports its estimates; the percentiles and worst case are printed from a separate
//! timed loop (each sample the mean of a batch of 64 calls, so the clock's own cost stays small).
//!
//! `cargo bench -p tools --bench kinematics`

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use hw_config::kinematics::Chain;
use hw_config::model::{rodyman_urdf, BASE_LINK, LEFT_GRASP_LINK, RODYMAN_URDF};
use nalgebra::SVector;
use tools::bench::stats::summarize;

struct KChain {
    serial: k::SerialChain<f64>,
}

fn k_chain() -> KChain {
    let dir = std::env::temp_dir().join(format!("rodyman-kin-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("rodyman.urdf");
    std::fs::write(&path, RODYMAN_URDF).expect("write URDF");
    let tree = k::Chain::<f64>::from_urdf_file(&path).expect("k parses the URDF");
    let _ = std::fs::remove_dir_all(&dir);
    let end = tree.find_link(LEFT_GRASP_LINK).expect("grasp link");
    let serial = k::SerialChain::from_end(end);
    assert_eq!(serial.dof(), 9);
    KChain { serial }
}

fn ours() -> Chain<9> {
    Chain::<9>::from_urdf(&rodyman_urdf(), BASE_LINK, LEFT_GRASP_LINK).expect("chain")
}

fn q_at(i: usize) -> [f64; 9] {
    std::array::from_fn(|k| 0.3 * ((i + k) as f64 * 0.37).sin())
}

fn k_eval(c: &KChain, q: &[f64; 9]) -> f64 {
    c.serial.set_joint_positions_unchecked(q);
    let t = c.serial.end_transform();
    let j = k::jacobian(&c.serial);
    t.translation.vector.x + j[(0, 0)]
}

fn ours_eval(c: &Chain<9>, q: &[f64; 9]) -> f64 {
    let (t, j) = c.fk_jacobian(&SVector::<f64, 9>::from_column_slice(q));
    t.translation.vector.x + j[(0, 0)]
}

fn bench(c: &mut Criterion) {
    let kc = k_chain();
    let oc = ours();
    // Same answer before timing anything.
    let q = q_at(3);
    let (a, b) = (k_eval(&kc, &q), ours_eval(&oc, &q));
    assert!((a - b).abs() < 1e-9, "k {a} vs ours {b}");

    let mut g = c.benchmark_group("fk_jacobian_torso_left_arm_9");
    let mut i = 0usize;
    g.bench_function("hw_config Chain<9>", |bch| {
        bch.iter(|| {
            i += 1;
            black_box(ours_eval(&oc, black_box(&q_at(i & 1023))))
        })
    });
    g.bench_function("k SerialChain", |bch| {
        bch.iter(|| {
            i += 1;
            black_box(k_eval(&kc, black_box(&q_at(i & 1023))))
        })
    });
    g.finish();

    let samples = |f: &dyn Fn(&[f64; 9]) -> f64| -> Vec<f64> {
        const BATCH: usize = 64;
        let qs: Vec<[f64; 9]> = (0..BATCH).map(q_at).collect();
        (0..20_000)
            .map(|_| {
                let t0 = Instant::now();
                for q in &qs {
                    black_box(f(black_box(q)));
                }
                t0.elapsed().as_secs_f64() * 1e9 / BATCH as f64
            })
            .collect()
    };
    let so = summarize(&samples(&|q| ours_eval(&oc, q)));
    let sk = summarize(&samples(&|q| k_eval(&kc, q)));
    for (name, s) in [("hw_config Chain<9>", &so), ("k SerialChain", &sk)] {
        println!(
            "{name:<20} ns/call  p50 {:8.1}  p99 {:8.1}  max {:8.1}  mean {:8.1}",
            s.p50, s.p99, s.max, s.mean
        );
    }
    println!(
        "speed-up over k: p50 {:.1}x  p99 {:.1}x",
        sk.p50 / so.p50,
        sk.p99 / so.p99
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
