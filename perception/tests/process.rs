//! The `perception` process end to end over iceoryx2: RgbdFrames rendered by the simulated camera
//! straight into loaned shared memory go in, DoughStates come out with the frame's timestamp, a
//! valid state for a frame with dough and the NoDough status (shape zeroed) for an empty plate.

use hw_config::dough::DoughShape;
use hw_config::plate::{CameraConfig, PlateConfig};
use ipc_schema::{ports, service, DoughState, PerceptionStatus, RgbdFrame};
use sim_camera::{render, Camera, Dough, RenderOptions, Scene};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn rgbd_frames_in_give_dough_states_out_with_their_timestamps_and_status() {
    let prefix = format!("test/perception_process/{}/", std::process::id());
    let mut child = Command::new(env!("CARGO_BIN_EXE_perception"))
        .args([
            "--source",
            "iceoryx2",
            "--max-frames",
            "2",
            "--prefix",
            &prefix,
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let node = ports::open_node("perception_process_test").unwrap();
    let frames =
        ports::publisher::<RgbdFrame>(&node, &format!("{prefix}{}", service::RGBD_FRAME)).unwrap();
    let states =
        ports::subscriber::<DoughState>(&node, &format!("{prefix}{}", service::DOUGH_STATE))
            .unwrap();
    let cam = Camera::from_config(&CameraConfig::default()).unwrap();
    let truth = DoughShape::disk([0.02, -0.01], 0.09, 36, 0.01);
    let with_dough = Scene::new(PlateConfig::default())
        .unwrap()
        .with_dough(Dough::Slab(truth.clone()));
    let empty = Scene::new(PlateConfig::default()).unwrap();
    let mut got = Vec::new();
    for (i, scene) in [&with_dough, &empty].into_iter().enumerate() {
        let ts = 1_000 + i as u64;
        let deadline = Instant::now() + Duration::from_secs(60);
        // The process may connect after the first send (no frame history): resend until answered.
        'frame: loop {
            assert!(Instant::now() < deadline, "no DoughState for frame {i}");
            let mut s = ports::loan_default(&frames).unwrap();
            let f = s.payload_mut();
            let (w, h) = (cam.width, cam.height);
            f.width = w as u32;
            f.height = h as u32;
            f.has_depth = 1;
            f.seq = i as u64;
            f.timestamp_ns = ts;
            f.intrinsics = cam.intrinsics;
            render(
                scene,
                &cam,
                &RenderOptions::default(),
                &mut f.rgb[..w * h * 3],
                Some(&mut f.depth_mm[..w * h]),
            )
            .unwrap();
            s.send().unwrap();
            let wait = Instant::now() + Duration::from_secs(3);
            while Instant::now() < wait {
                while let Some(st) = states.receive().unwrap() {
                    if st.frame_timestamp_ns == ts {
                        got.push(*st);
                        break 'frame;
                    }
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
    let status = child.wait().unwrap();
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
