//! Planner latency (issue 5 targets: one greedy decision p99 <= 5 ms with the default LUT, a
//! multi-step plan <= 200 ms), beside a baseline measured in the same run: one cost evaluation of
//! eq. 9.6 on the plate grid (a decision makes one per grid action).
//!
//! Two tables: the shipped `planner/data/default.lut` (SPH, when present) and a larger LUT built
//! with the analytic stand-in model (`planner::standin`, TEST FIXTURE: a table with more states
//! than the shipped one, so the interpolation does real neighbour work; its physics is not
//! measured here, only the planner's time).
//!
//! Criterion reports its mean; the percentiles and worst case the targets are stated in are
//! printed from a separate timed loop.
//!
//! `cargo bench -p tools --bench planner`

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use planner::lut::{ActionGrid, Lut};
use planner::{Planner, PlannerConfig};
use tools::bench::stats::summarize;

fn tables() -> Vec<(&'static str, Lut)> {
    let mut v = Vec::new();
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../planner/data/default.lut");
    match Lut::read(shipped) {
        Ok(l) => v.push(("shipped SPH LUT", l)),
        Err(e) => eprintln!("planner bench: no shipped LUT ({e}); stand-in only"),
    }
    let ball = DoughShape::ball(300e-6, 36);
    v.push((
        "stand-in LUT",
        planner::standin::lut(&ball, 400, &ActionGrid::default()),
    ));
    v
}

fn report(name: &str, samples_ms: &[f64]) {
    let s = summarize(samples_ms);
    println!(
        "{name}: n {} p50 {:.3} ms p99 {:.3} ms max {:.3} ms mean {:.3} ms",
        s.n, s.p50, s.p99, s.max, s.mean
    );
}

fn time_ms(n: usize, mut f: impl FnMut()) -> Vec<f64> {
    (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let map = HardwareMap::default_map();
    let ball = DoughShape::ball(map.dough.volume, map.dough.n_radii);
    let target = DoughShape::ellipse([0.0, 0.0], 0.11, 0.07, 0.5, 36, 0.01);
    // States met along a plan: the ball, and a half-flattened disk.
    let mid = DoughShape::disk([0.0, 0.0], 0.07, 36, 0.02);
    for (name, lut) in tables() {
        let p = Planner::new(lut, &target, &map, PlannerConfig::default()).expect("planner");
        let pr = p.problem();
        let mut g = c.benchmark_group(name);
        g.sample_size(30);
        g.bench_function("baseline: one cost (eq. 9.6)", |b| {
            b.iter(|| black_box(p.cost.cost(black_box(&ball))))
        });
        g.bench_function("greedy decision from the ball", |b| {
            b.iter(|| black_box(pr.decide(black_box(&ball)).ok()))
        });
        g.bench_function("beam plan from the ball", |b| {
            b.iter(|| black_box(p.plan(black_box(&ball), true).ok()))
        });
        g.finish();
        report(
            &format!("{name}: baseline one cost"),
            &time_ms(2000, || {
                black_box(p.cost.cost(&ball));
            }),
        );
        for (sname, s) in [("ball", &ball), ("70 mm disk", &mid)] {
            report(
                &format!("{name}: greedy decision on the {sname}"),
                &time_ms(300, || {
                    black_box(pr.decide(s).ok());
                }),
            );
        }
        report(
            &format!("{name}: greedy plan from the ball"),
            &time_ms(30, || {
                black_box(p.plan(&ball, false).ok());
            }),
        );
        report(
            &format!("{name}: beam plan from the ball"),
            &time_ms(30, || {
                black_box(p.plan(&ball, true).ok());
            }),
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
