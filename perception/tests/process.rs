//! The `perception` process end to end over iceoryx2: RgbdFrames rendered by the simulated camera
//! straight into loaned shared memory go in, DoughStates come out with the frame's timestamp, a
//! valid state for a frame with dough and the NoDough status (shape zeroed) for an empty plate; a
//! frame of another schema version or larger than the payload gets the BadFrame status and the
//! process goes on to answer the next frame.

use hw_config::dough::DoughShape;
use hw_config::plate::{CameraConfig, PlateConfig};
use ipc_schema::{ports, service, DoughState, PerceptionStatus, RgbdFrame};
use sim_camera::{render, Camera, Dough, RenderOptions, Scene};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The spawned `perception`, killed and reaped when the test ends however it ends: after a failed
/// assertion nobody sends the frames it waits for, and it would wait for ever (holding its
/// iceoryx2 node and the test harness's stderr).
struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        // Errors are ignored on purpose: the child may have exited (and been reaped by the test's
        // own wait) already, and a drop during a panic must not panic again.
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The test's node `name` with the frame publisher and the state subscriber under `prefix`.
fn test_ports(
    name: &str,
    prefix: &str,
) -> (
    ports::IpcNode,
    ports::Publisher<RgbdFrame>,
    ports::Subscriber<DoughState>,
) {
    let node = ports::open_node(name).unwrap();
    let frames = ports::publisher(&node, &format!("{prefix}{}", service::RGBD_FRAME)).unwrap();
    let states = ports::subscriber(&node, &format!("{prefix}{}", service::DOUGH_STATE)).unwrap();
    (node, frames, states)
}

/// Starts `perception` on the iceoryx2 source under `prefix`, stopping after `max_frames`.
fn spawn_perception(prefix: &str, max_frames: u64) -> KillOnDrop {
    spawn_perception_with(prefix, max_frames, &[])
}

/// [`spawn_perception`] with more arguments.
fn spawn_perception_with(prefix: &str, max_frames: u64, extra: &[&str]) -> KillOnDrop {
    KillOnDrop(
        Command::new(env!("CARGO_BIN_EXE_perception"))
            .args([
                "--source",
                "iceoryx2",
                "--max-frames",
                &max_frames.to_string(),
                "--prefix",
                prefix,
            ])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    )
}

#[test]
fn rgbd_frames_in_give_dough_states_out_with_their_timestamps_and_status() {
    let prefix = format!("test/perception_process/{}/", std::process::id());
    let mut child = spawn_perception(&prefix, 2);
    let (_node, frames, states) = test_ports("perception_process_test", &prefix);
    let cam = Camera::from_config(&CameraConfig::default()).unwrap();
    let truth = DoughShape::disk([0.02, -0.01], 0.09, 36, 0.01);
    let with_dough = Scene::new(PlateConfig::default())
        .unwrap()
        .with_dough(Dough::Slab(truth.clone()));
    let empty = Scene::new(PlateConfig::default()).unwrap();
    let mut got = Vec::new();
    for (i, scene) in [&with_dough, &empty].into_iter().enumerate() {
        // The process may connect after the first send (no frame history): resent until
        // answered.
        got.push(answer(
            &mut child,
            &frames,
            &states,
            1_000 + i as u64,
            true,
            |f| {
                let (w, h) = (cam.width, cam.height);
                f.width = w as u32;
                f.height = h as u32;
                f.has_depth = 1;
                f.seq = i as u64;
                f.intrinsics = cam.intrinsics;
                render(
                    scene,
                    &cam,
                    &RenderOptions::default(),
                    &mut f.rgb[..w * h * 3],
                    Some(&mut f.depth_mm[..w * h]),
                )
                .unwrap();
            },
        ));
    }
    let status = child.0.wait().unwrap();
    assert!(status.success(), "perception exited with {status}");
    assert_eq!(got[0].status, PerceptionStatus::Ok.code());
    assert_eq!(got[0].n_radii, 36);
    assert!((got[0].center[0] - 0.02).abs() < 1e-3 && (got[0].center[1] + 0.01).abs() < 1e-3);
    assert!((got[0].radii[0] - 0.09).abs() < 1e-3 && (got[0].thickness - 0.01).abs() < 1e-3);
    assert!(got[0].timestamp_ns >= got[0].frame_timestamp_ns);
    assert_eq!(got[1].status, PerceptionStatus::NoDough.code());
    assert_eq!(got[1].n_radii, 0);
    assert!(got[1].seq > got[0].seq);
}

/// Sends one frame stamped `ts` (its header and image set by `fill`) and returns the DoughState
/// published for it. With `resend`, the frame is sent again every 3 s until answered: the process
/// may subscribe after the first send, and iceoryx2 keeps no history for it. Without, it is sent
/// once, so that the process never sees a frame twice and `--max-frames` counts exactly. Fails at
/// once if the process exits before answering (a frame it panics on, say).
fn answer(
    child: &mut KillOnDrop,
    frames: &ports::Publisher<RgbdFrame>,
    states: &ports::Subscriber<DoughState>,
    ts: u64,
    resend: bool,
    fill: impl Fn(&mut RgbdFrame),
) -> DoughState {
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut next_send = Instant::now();
    loop {
        assert!(Instant::now() < deadline, "no DoughState for frame {ts}");
        // What was published before an exit is read first: a process stopping at --max-frames
        // exits right after answering.
        while let Some(st) = states.receive().unwrap() {
            if st.frame_timestamp_ns == ts {
                return *st;
            }
        }
        if let Some(status) = child.0.try_wait().unwrap() {
            while let Some(st) = states.receive().unwrap() {
                if st.frame_timestamp_ns == ts {
                    return *st;
                }
            }
            panic!("perception exited with {status} before answering frame {ts}");
        }
        if Instant::now() >= next_send {
            let mut s = ports::loan_default(frames).unwrap();
            let f = s.payload_mut();
            f.timestamp_ns = ts;
            fill(f);
            s.send().unwrap();
            next_send = if resend {
                Instant::now() + Duration::from_secs(3)
            } else {
                deadline
            };
        }
        while let Some(st) = states.receive().unwrap() {
            if st.frame_timestamp_ns == ts {
                return *st;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_frame_of_another_schema_version_or_larger_than_the_payload_is_a_bad_frame_and_the_next_is_read(
) {
    let prefix = format!("test/perception_process_bad/{}/", std::process::id());
    let mut child = spawn_perception(&prefix, 4);
    let (_node, frames, states) = test_ports("perception_process_bad_test", &prefix);
    let cam = Camera::from_config(&CameraConfig::default()).unwrap();
    let (w, h) = (cam.width, cam.height);
    // Every frame carries the same good image of a dough, so that only its header can make it a
    // bad frame: without the checks the first would give a valid state, the second would slice
    // past the payload, the third would be read as a 640 px wide image.
    let truth = DoughShape::disk([0.02, -0.01], 0.09, 36, 0.01);
    let scene = Scene::new(PlateConfig::default())
        .unwrap()
        .with_dough(Dough::Slab(truth));
    let sim_camera::RgbdImage {
        rgb,
        depth_mm: depth,
    } = sim_camera::render_owned(&scene, &cam, &RenderOptions::default()).unwrap();
    let good = |f: &mut RgbdFrame| {
        f.width = w as u32;
        f.height = h as u32;
        f.has_depth = 1;
        f.intrinsics = cam.intrinsics;
        f.rgb[..w * h * 3].copy_from_slice(&rgb);
        f.depth_mm[..w * h].copy_from_slice(&depth);
    };
    let newer = answer(&mut child, &frames, &states, 2_000, true, |f| {
        good(f);
        f.version = ipc_schema::SCHEMA_VERSION + 1;
    });
    let wide = answer(&mut child, &frames, &states, 2_001, false, |f| {
        good(f);
        f.width = ipc_schema::MAX_IMAGE_WIDTH as u32 + 1;
    });
    // 640 x 961 pixels fit the payload's bytes; the height alone is beyond it.
    let tall = answer(&mut child, &frames, &states, 2_002, false, |f| {
        good(f);
        f.width = 640;
        f.height = ipc_schema::MAX_IMAGE_HEIGHT as u32 + 1;
    });
    for (what, st) in [
        ("newer version", &newer),
        ("too wide", &wide),
        ("too tall", &tall),
    ] {
        assert_eq!(
            st.status,
            PerceptionStatus::BadFrame.code(),
            "{what}: {st:?}"
        );
        assert_eq!((st.n_radii, st.thickness, st.area), (0, 0.0, 0.0), "{what}");
    }
    // Still running and reading: the same image with a sound header is a dough.
    let ok = answer(&mut child, &frames, &states, 2_003, false, good);
    assert_eq!(ok.status, PerceptionStatus::Ok.code(), "{ok:?}");
    assert!((ok.radii[0] - 0.09).abs() < 1e-3 && (ok.thickness - 0.01).abs() < 1e-3);
    assert!(ok.seq > tall.seq && tall.seq > wide.seq && wide.seq > newer.seq);
    let status = child.0.wait().unwrap();
    assert!(status.success(), "perception exited with {status}");
}

#[test]
fn with_a_map_the_plate_and_the_radius_count_are_the_maps() {
    // A map whose descriptor has 24 radii: without --bins perception must describe the dough
    // with 24, as the planner reading the same map expects.
    let dir = tempfile::tempdir().unwrap();
    let mut map = hw_config::map::HardwareMap::default_map();
    map.dough.n_radii = 24;
    let map_path = dir.path().join("map.toml");
    std::fs::write(&map_path, map.to_toml_string()).unwrap();
    let prefix = format!("test/perception_process_map/{}/", std::process::id());
    let mut child = spawn_perception_with(&prefix, 1, &["--map", map_path.to_str().unwrap()]);
    let (_node, frames, states) = test_ports("perception_process_map_test", &prefix);
    let cam = Camera::from_config(&CameraConfig::default()).unwrap();
    let (w, h) = (cam.width, cam.height);
    let scene = Scene::new(PlateConfig::default())
        .unwrap()
        .with_dough(Dough::Slab(DoughShape::disk([0.0, 0.0], 0.08, 36, 0.012)));
    let st = answer(&mut child, &frames, &states, 3_000, true, |f| {
        f.width = w as u32;
        f.height = h as u32;
        f.has_depth = 1;
        f.intrinsics = cam.intrinsics;
        render(
            &scene,
            &cam,
            &RenderOptions::default(),
            &mut f.rgb[..w * h * 3],
            Some(&mut f.depth_mm[..w * h]),
        )
        .unwrap();
    });
    assert_eq!(st.status, PerceptionStatus::Ok.code(), "{st:?}");
    assert_eq!(st.n_radii, 24);
    assert!((st.radii[0] - 0.08).abs() < 1e-3, "{}", st.radii[0]);
    let status = child.0.wait().unwrap();
    assert!(status.success(), "perception exited with {status}");
}
