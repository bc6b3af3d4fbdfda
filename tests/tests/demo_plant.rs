//! The dough plant and perception as the demo runs them, without the robot: this test plays the
//! part of rt_control, publishing a RobotState whose rolling pin comes down onto the ball's
//! centre, rolls outward along +x of the plate at 10 mm (the primitive of pinpath::plan) and lifts
//! off. The plant must notice the pass, deform the dough with SPH and show it to the camera;
//! perception (its own process) must then see a flattened dough, pushed towards +x, longer along
//! x than across, in a frame newer than the pass.

use std::process::{Child, Command, Stdio};

use std::time::{Duration, Instant};
use tests::bin;

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;
use ipc_schema::{ports, service, DoughState, PerceptionStatus, RobotState};
use nalgebra::{Point3, UnitQuaternion};

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child's pid; SIGTERM lets it release its iceoryx2 ports.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(5) {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn shape(d: &DoughState) -> Option<DoughShape> {
    (PerceptionStatus::try_from(d.status) == Ok(PerceptionStatus::Ok)).then(|| DoughShape {
        center: d.center,
        theta: d.theta,
        radii: d.radii[..d.n_radii as usize].to_vec(),
        thickness: d.thickness,
    })
}

#[test]
fn a_pin_rolled_through_the_ball_along_x_flattens_and_stretches_it_along_x_as_perception_sees_it() {
    // `bin` says how to build the binaries when they are missing.
    let (rodyman, perception) = (bin("rodyman"), bin("perception"));
    let out = tempfile::tempdir().unwrap();
    let node = ports::open_node("test_demo_plant").unwrap();
    let robot = ports::publisher::<RobotState>(&node, service::ROBOT_STATE).unwrap();
    let dough = ports::subscriber::<DoughState>(&node, service::DOUGH_STATE).unwrap();
    let quiet = || Stdio::from(std::fs::File::create(out.path().join("log.txt")).unwrap());
    let _plant = Kill(
        tests::dies_with_test(&mut Command::new(&rodyman))
            .args(["plant", "--duration", "120", "--out"])
            .arg(out.path())
            .stdout(Stdio::null())
            .stderr(quiet())
            .spawn()
            .unwrap(),
    );
    let _perception = Kill(
        // At most two minutes of frames at the camera's 15 Hz, the plant's own duration.
        tests::dies_with_test(&mut Command::new(&perception))
            .args(["--source", "iceoryx2", "--max-frames", "1800"])
            .stdout(Stdio::null())
            .stderr(Stdio::from(
                std::fs::File::create(out.path().join("perception.txt")).unwrap(),
            ))
            .spawn()
            .unwrap(),
    );
    let map = HardwareMap::default_map();
    let plate_in_base = map.plate_in_base.isometry();
    let r_pin = map.rolling_pin.radius;
    let publish = |x: f64, z_bottom: f64| {
        let p = plate_in_base * Point3::new(x, 0.0, z_bottom + r_pin);
        let q = plate_in_base.rotation * UnitQuaternion::identity();
        let mut s = ports::loan_default(&robot).unwrap();
        let r = s.payload_mut();
        r.timestamp_ns = ipc_schema::monotonic_ns();
        r.pin_measured.position = [p.x, p.y, p.z];
        r.pin_measured.orientation_xyzw = [q.i, q.j, q.k, q.w];
        s.send().unwrap();
    };
    let latest = |since_ns: u64, timeout: Duration| -> Option<DoughShape> {
        let t = Instant::now();
        let mut found = None;
        while t.elapsed() < timeout {
            while let Some(s) = dough.receive().unwrap() {
                let d = *s.payload();
                if d.frame_timestamp_ns > since_ns {
                    if let Some(sh) = shape(&d) {
                        found = Some(sh);
                    }
                }
            }
            if found.is_some() {
                return found;
            }
            publish(0.0, 0.10);
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    };
    let logs = || {
        format!(
            "plant: {}\nperception: {}",
            std::fs::read_to_string(out.path().join("log.txt")).unwrap_or_default(),
            std::fs::read_to_string(out.path().join("perception.txt")).unwrap_or_default()
        )
    };
    let before = latest(0, Duration::from_secs(30))
        .unwrap_or_else(|| panic!("perception saw the ball\n{}", logs()));
    let ball_r = map.dough.ball_radius();
    // A ball seen by a tilted camera: its outline is not its equator, and perception's accuracy
    // targets are for sheets; 15 % tells a ball from anything else on the plate.
    assert!(
        (before.radii[0] - ball_r).abs() < 0.15 * ball_r,
        "the ball is seen with its radius: {} vs {}",
        before.radii[0],
        ball_r
    );
    // Down onto the centre, outward along +x at 10 mm and 0.1 m/s, up beyond the edge.
    for i in 0..=50 {
        publish(0.0, 0.10 - (0.09 * i as f64 / 50.0));
        std::thread::sleep(Duration::from_millis(5));
    }
    let steps = 300;
    for i in 0..=steps {
        publish(0.15 * i as f64 / steps as f64, 0.010);
        std::thread::sleep(Duration::from_millis(5));
    }
    for i in 0..=50 {
        publish(0.15, 0.010 + 0.09 * i as f64 / 50.0);
        std::thread::sleep(Duration::from_millis(5));
    }
    let lifted = ipc_schema::monotonic_ns();
    let after = latest(lifted, Duration::from_secs(90))
        .unwrap_or_else(|| panic!("a fresh observation after the pass\n{}", logs()));
    let log = std::fs::read_to_string(out.path().join("log.txt")).unwrap_or_default();
    assert!(
        log.contains("pass 1"),
        "the plant simulated the pass: {log}"
    );
    let along = after.radius_at(0.0) + after.radius_at(std::f64::consts::PI);
    let across = after.radius_at(std::f64::consts::FRAC_PI_2)
        + after.radius_at(-std::f64::consts::FRAC_PI_2);
    assert!(
        along > across,
        "stretched along the travel: {along:.3} m along x vs {across:.3} m across"
    );
    assert!(
        after.center[0] > before.center[0] + 0.01,
        "pushed along +x: centre x {:.3} m from {:.3}",
        after.center[0],
        before.center[0]
    );
    assert!(
        after.area() > 1.5 * before.area(),
        "flattened: area {:.4} m^2 from {:.4}",
        after.area(),
        before.area()
    );
    assert!(
        out.path().join("pass_01.png").exists(),
        "the plant drew the pass"
    );
}
