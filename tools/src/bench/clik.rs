//! `rodyman bench clik`: the cost of one bimanual CLIK step and of FK + Jacobian of the 9-joint
//! torso + left arm chain, ours against the `k` crate measured in the same run, and the heap
//! allocations per CLIK step (counted by the process's global allocator, defined here: the
//! `alloc_count` crate's).

use anyhow::{Context, Result};
use clap::Parser;
use hw_config::kinematics::Chain;
use hw_config::map::HardwareMap;
use hw_config::model::{BASE_LINK, LEFT_GRASP_LINK};
use nalgebra::{Isometry3, SVector, Translation3, Vector3};
use rt_control::clik::{Grasp, JointVec, PinReference};
use rt_control::controller::Kinematics;

// The `rodyman` binary's global allocator, so that benchmarks can report allocations per
// operation: the system allocator, counting only on a thread inside `allocations_in`, at the cost
// of one thread-local read per allocation elsewhere.
#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

#[derive(Debug, Parser)]
struct Args {
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Timed iterations of each operation.
    #[arg(long, default_value_t = 20_000)]
    samples: usize,
    /// Hardware map (TOML); the embedded default when omitted.
    #[arg(long)]
    map: Option<std::path::PathBuf>,
}

fn now_ns() -> u64 {
    ipc_schema::monotonic_ns()
}

fn summary_json(s: &crate::bench::stats::Summary) -> serde_json::Value {
    serde_json::json!({"p50": s.p50, "p90": s.p90, "p99": s.p99, "p999": s.p999, "max": s.max, "mean": s.mean, "n": s.n})
}

/// Entry point.
pub fn run(args: &[String]) -> Result<()> {
    let a: Args = crate::cli::parse("bench clik", args)?;
    if a.samples == 0 {
        anyhow::bail!("--samples must be at least 1");
    }
    let map = HardwareMap::load_validated(a.map.as_deref()).context("hardware map")?;
    let robot = map.robot().context("robot model")?;
    // Measure as the loop runs: SCHED_FIFO and locked memory where permitted, so that the
    // figures are the computation and not the other processes of a shared machine.
    let rt = rt_control::rt::prepare_thread(&rt_control::rt::RtRequest {
        priority: (map.rt.priority > 0).then_some(map.rt.priority),
        cpu: None,
        lock_memory: true,
    });
    for w in &rt.warnings {
        eprintln!("bench clik: warning: {w}");
    }
    let k = Kinematics::from_map(&map, &robot).context("kinematics")?;
    let mut clik = k.clik;
    let dt = clik.settings().dt;

    // Hold the pin as the grasp says: converge from the natural posture first (untimed).
    let q0 = JointVec::from_fn(|i, _| map.gains.posture[i]);
    let hands = clik.hands(&q0);
    clik.set_grasp(Grasp::capture(&hands, map.rolling_pin.grip_separation));
    let home = clik.pin_pose(&hands);
    let mut q = q0;
    let mut dq = JointVec::zeros();
    for _ in 0..3000 {
        let s = clik.step(&q, &dq, &PinReference::hold(home))?;
        dq = s.dq;
        q += dq * dt;
    }

    // Timed: tracking a moving reference (a primitive pass at 5 cm/s with a slow turn), the
    // steady state of the loop.
    let n = a.samples;
    let mut clik_us = Vec::with_capacity(n);
    let ((), allocations) = alloc_count::allocations_in(|| {
        for i in 0..n {
            let t = i as f64 * dt;
            let phase = (t * 0.5).sin();
            let r = PinReference {
                pose: Isometry3::from_parts(
                    Translation3::from(
                        home.translation.vector + Vector3::new(0.05 * phase, 0.0, 0.0),
                    ),
                    nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1 * phase)
                        * home.rotation,
                ),
                linear_velocity: Vector3::new(0.025 * (t * 0.5).cos(), 0.0, 0.0),
                angular_velocity: Vector3::new(0.0, 0.0, 0.05 * (t * 0.5).cos()),
            };
            let t0 = now_ns();
            let s = clik.step(&q, &dq, &r);
            let t1 = now_ns();
            if let Ok(s) = s {
                dq = s.dq;
                q += dq * dt;
            }
            clik_us.push((t1 - t0) as f64 * 1e-3);
        }
    });
    // The timing vector was reserved before counting; whatever was counted is the CLIK's.

    // FK + Jacobian of torso + left arm: ours.
    let chain = Chain::<9>::from_urdf(&robot, BASE_LINK, LEFT_GRASP_LINK)
        .map_err(|e| anyhow::anyhow!("chain: {e}"))?;
    let qs: Vec<SVector<f64, 9>> = (0..n)
        .map(|i| SVector::<f64, 9>::from_fn(|j, _| 0.3 * ((i * 7 + j * 13) as f64 * 0.01).sin()))
        .collect();
    let mut ours_us = Vec::with_capacity(n);
    let mut sink = 0.0;
    for qi in &qs {
        let t0 = now_ns();
        let (x, j) = chain.fk_jacobian(qi);
        let t1 = now_ns();
        sink += x.translation.x + j[(0, 0)];
        ours_us.push((t1 - t0) as f64 * 1e-3);
    }

    // The same with the `k` crate (it parses URDF with its own urdf-rs: give it the file).
    let dir = tempfile::tempdir().context("temporary directory")?;
    let urdf_path = dir.path().join("rodyman.urdf");
    std::fs::write(&urdf_path, hw_config::model::RODYMAN_URDF).context("writing the URDF")?;
    let kchain =
        k::Chain::<f64>::from_urdf_file(&urdf_path).map_err(|e| anyhow::anyhow!("k: {e}"))?;
    let end = kchain
        .find_link(LEFT_GRASP_LINK)
        .context("k: no left grasp link")?;
    let serial = k::SerialChain::from_end(end);
    if serial.dof() != 9 {
        anyhow::bail!("k: the left chain has {} joints, expected 9", serial.dof());
    }
    let mut k_us = Vec::with_capacity(n);
    let mut buf = vec![0.0; 9];
    for qi in &qs {
        buf.copy_from_slice(qi.as_slice());
        let t0 = now_ns();
        serial.set_joint_positions_unchecked(&buf);
        let x = serial.end_transform();
        let j = k::jacobian(&serial);
        let t1 = now_ns();
        sink += x.translation.x + j[(0, 0)];
        k_us.push((t1 - t0) as f64 * 1e-3);
    }
    std::hint::black_box(sink);

    let clik_s = crate::bench::stats::summarize(&clik_us);
    let ours = crate::bench::stats::summarize(&ours_us);
    let theirs = crate::bench::stats::summarize(&k_us);
    let per_cycle = allocations as f64 / n as f64;
    let out = serde_json::json!({
        "clik_step_us": summary_json(&clik_s),
        "fk_jac_us": summary_json(&ours),
        "baseline_k_fk_jac_us": summary_json(&theirs),
        "speedup_p50_vs_k": theirs.p50 / ours.p50,
        "allocations_per_cycle": per_cycle,
        "samples": n,
        "sched_fifo": rt.fifo,
    });
    if a.json {
        crate::outln!("{}", serde_json::to_string_pretty(&out)?)?;
    } else {
        crate::outln!(
            "CLIK step      p50 {:7.2} us  p99 {:7.2} us  max {:7.2} us  ({} allocations / step)",
            clik_s.p50,
            clik_s.p99,
            clik_s.max,
            per_cycle
        )?;
        crate::outln!(
            "FK+J ours      p50 {:7.3} us  p99 {:7.3} us  max {:7.2} us",
            ours.p50,
            ours.p99,
            ours.max
        )?;
        crate::outln!(
            "FK+J k crate   p50 {:7.3} us  p99 {:7.3} us  max {:7.2} us  (ours {:.1}x faster at p50)",
            theirs.p50,
            theirs.p99,
            theirs.max,
            theirs.p50 / ours.p50
        )?;
    }
    Ok(())
}
