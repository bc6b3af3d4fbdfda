//! Deterministic mutation fuzzing of every parser of outside input (issue 8), on stable Rust.
//!
//! `cargo fuzz` needs a nightly toolchain (`-Z sanitizer`), which this machine cannot fetch; this
//! harness is crate-free instead: a seeded PRNG (splitmix64) mutates valid seeds (bit flips, byte
//! overwrites with boundary values, truncations, deletions, duplications, splices of two seeds,
//! token insertions for text formats) and feeds each parser under `catch_unwind`. A parser passes
//! when it returns `Ok` or its typed error, never panics. Targets:
//!
//! - `lut`: `planner::lut::Lut::from_bytes` (half the inputs get their CRC-32 re-sealed so the
//!   mutations reach the body past the checksum), then `validate`, `by_state`, `expect_grid`;
//! - `hwmap`: `hw_config::map::HardwareMap::from_toml_str`, then `validate` against the embedded URDF;
//! - `urdf`: `hw_config::model::parse_urdf`, then the chains rt_control builds (`Chain<9>` per arm,
//!   `Chain<4>` to the camera, `DynChain`), FK and Jacobian at zero and mid-limits, and the map's
//!   validation against the mutated robot;
//! - `can`: `rt_control::can::codec::decode` of raw frames (any 11-bit or 29-bit id, any length
//!   0..=64 as the transports deliver them) and of mutated encodings of valid messages;
//! - `dough`: `serde_json` into `hw_config::dough::DoughShape` + `validate` (and its geometry and
//!   the planner's cost model on it), and `planner::target::parse_state` of mutated target specs
//!   and STATE.json files.
//!
//! Budget: `FUZZ_ITERS` iterations per target (default a few thousand, ~seconds in release);
//! `FUZZ_SEED` changes the seed. `tools/scripts/fuzz.sh` runs a longer budget. A panicking input is
//! written to `target/fuzz-crashes/TARGET-SEED-ITER.bin` and printed in hex when short.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use hw_config::dough::DoughShape;
use hw_config::kinematics::{Chain, DynChain};
use hw_config::map::{HardwareMap, DEFAULT_MAP_TOML};
use hw_config::model::{
    parse_urdf, rodyman_urdf, BASE_LINK, CAMERA_OPTICAL_LINK, LEFT_GRASP_LINK, RIGHT_GRASP_LINK,
    RODYMAN_URDF,
};
use planner::lut::{ActionGrid, Lut};
use rt_control::can::codec::{decode, encode};
use rt_control::can::CanFrame;

/// splitmix64: small, seedable, good enough to drive mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
    fn chance(&mut self, one_in: usize) -> bool {
        self.below(one_in) == 0
    }
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Iterations of a target: `FUZZ_ITERS` when set, else the target's default.
fn iters(default: u64) -> u64 {
    env_u64("FUZZ_ITERS", default)
}

const INTERESTING: &[u8] = &[0x00, 0x01, 0x7F, 0x80, 0xFE, 0xFF, b'0', b'-', b'.', b'"'];

/// Tokens that reach the corners of the text formats (TOML, XML, JSON, target specs).
const TOKENS: &[&str] = &[
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-320",
    "-0",
    "0",
    "-1",
    "4294967296",
    "18446744073709551616",
    "9999999999999999999999",
    "\"",
    "'",
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "=",
    ",",
    ":",
    "\n",
    "\\u0000",
    "\\",
    "<",
    ">",
    "/>",
    "</",
    "<!--",
    "&amp;",
    "&#0;",
    "x",
    "@",
    "true",
    "null",
    "[]",
    "{}",
    "\"\"",
    "0x7FF",
    "1_000_000",
];

/// One mutation of `buf`, possibly splicing from `other`.
fn mutate_once(rng: &mut Rng, buf: &mut Vec<u8>, other: &[u8], text: bool) {
    let len = buf.len();
    match rng.below(if text { 9 } else { 8 }) {
        // Bit flip.
        0 if len > 0 => {
            let i = rng.below(len);
            buf[i] ^= 1 << rng.below(8);
        }
        // Boundary byte.
        1 if len > 0 => {
            let i = rng.below(len);
            buf[i] = INTERESTING[rng.below(INTERESTING.len())];
        }
        // Random byte.
        2 if len > 0 => {
            let i = rng.below(len);
            buf[i] = rng.next() as u8;
        }
        // Truncation.
        3 => buf.truncate(rng.below(len + 1)),
        // Deletion of a range.
        4 if len > 0 => {
            let a = rng.below(len);
            let b = (a + 1 + rng.below(64.min(len - a))).min(len);
            buf.drain(a..b);
        }
        // Duplication of a range.
        5 if len > 0 => {
            let a = rng.below(len);
            let b = (a + 1 + rng.below(64.min(len - a))).min(len);
            let chunk = buf[a..b].to_vec();
            let at = rng.below(len + 1);
            buf.splice(at..at, chunk);
        }
        // Splice: a range of the other seed replaces a range of this one.
        6 if !other.is_empty() => {
            let a = rng.below(len + 1);
            let b = (a + rng.below(256)).min(len);
            let oa = rng.below(other.len());
            let ob = (oa + 1 + rng.below(256)).min(other.len());
            buf.splice(a..b, other[oa..ob].iter().copied());
        }
        // A 4-byte little-endian boundary integer (counts and lengths of binary formats).
        7 if len >= 4 => {
            let i = rng.below(len - 3);
            let v: u32 = [0, 1, 0x7FFF_FFFF, 0x8000_0000, 0xFFFF_FFFF, 1 << 20][rng.below(6)];
            buf[i..i + 4].copy_from_slice(&v.to_le_bytes());
        }
        // Token insertion or replacement (text).
        8 => {
            let t = TOKENS[rng.below(TOKENS.len())].as_bytes();
            let a = rng.below(len + 1);
            let b = if rng.chance(2) {
                (a + rng.below(8)).min(len)
            } else {
                a
            };
            buf.splice(a..b, t.iter().copied());
        }
        _ => {
            // The chosen mutation did not apply (empty buffer): append a random byte.
            buf.push(rng.next() as u8);
        }
    }
}

/// A mutant of one of `seeds`: 1..=8 stacked mutations.
fn mutant(rng: &mut Rng, seeds: &[Vec<u8>], text: bool) -> Vec<u8> {
    let mut buf = seeds[rng.below(seeds.len())].clone();
    let other = &seeds[rng.below(seeds.len())];
    for _ in 0..1 + rng.below(8) {
        mutate_once(rng, &mut buf, other, text);
    }
    buf
}

/// A panicking input.
#[derive(Debug)]
struct Crash {
    iteration: u64,
    message: String,
    file: PathBuf,
    hex: Option<String>,
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic".into()
    }
}

/// Runs `target` on `n` mutants of `seeds`; returns the crashes and the slowest input's time.
/// `prepare` may rewrite a mutant (e.g. re-seal a checksum) before it is fed.
fn fuzz(
    name: &str,
    seeds: &[Vec<u8>],
    text: bool,
    n: u64,
    prepare: impl Fn(&mut Rng, &mut Vec<u8>),
    target: impl Fn(&[u8]) -> bool,
) -> Report {
    let seed = env_u64("FUZZ_SEED", 0x5EED_0008);
    let mut rng = Rng(seed
        ^ name
            .bytes()
            .fold(0u64, |h, b| h.wrapping_mul(31) ^ b as u64));
    let mut crashes = Vec::new();
    let mut slowest = Duration::ZERO;
    let mut accepted = 0u64;
    let mut seeds_accepted = 0u64;
    let t0 = Instant::now();
    // The seeds themselves first: they must parse without panicking too.
    let inputs = seeds.len() as u64 + n;
    for it in 0..inputs {
        let mut input = if (it as usize) < seeds.len() {
            seeds[it as usize].clone()
        } else {
            let mut m = mutant(&mut rng, seeds, text);
            prepare(&mut rng, &mut m);
            m
        };
        if input.len() > 4 << 20 {
            input.truncate(4 << 20);
        }
        let t = Instant::now();
        let r = catch_unwind(AssertUnwindSafe(|| target(&input)));
        slowest = slowest.max(t.elapsed());
        if let Ok(true) = r {
            accepted += 1;
            if (it as usize) < seeds.len() {
                seeds_accepted += 1;
            }
        }
        if let Err(p) = r {
            let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/fuzz-crashes");
            let _ = std::fs::create_dir_all(&dir);
            let file = dir.join(format!("{name}-{seed:x}-{it}.bin"));
            let _ = std::fs::write(&file, &input);
            crashes.push(Crash {
                iteration: it,
                message: panic_message(p.as_ref()),
                file,
                hex: (input.len() <= 2048).then(|| hex(&input)),
            });
            if crashes.len() >= 20 {
                break;
            }
        }
    }
    eprintln!(
        "fuzz {name}: {inputs} inputs ({accepted} accepted by the parser) in {:.2} s, slowest {:.1} ms, {} crash(es)",
        t0.elapsed().as_secs_f64(),
        slowest.as_secs_f64() * 1e3,
        crashes.len()
    );
    Report {
        crashes,
        seeds_accepted,
    }
}

/// What one target's run found.
struct Report {
    crashes: Vec<Crash>,
    /// Seeds the parser accepted: the deeper checks behind the parser ran on at least these.
    seeds_accepted: u64,
}

fn assert_clean(name: &str, r: Report) {
    let Report {
        crashes,
        seeds_accepted,
    } = r;
    for c in &crashes {
        eprintln!(
            "CRASH {name} iteration {}: {}\n  input: {}\n  hex: {}",
            c.iteration,
            c.message,
            c.file.display(),
            c.hex.as_deref().unwrap_or("(long: see the file)")
        );
    }
    assert!(
        crashes.is_empty(),
        "{name}: {} panicking input(s)",
        crashes.len()
    );
    // A parser that refused everything would pass without the checks behind it ever running.
    assert!(
        seeds_accepted > 0,
        "{name}: the parser accepted none of the valid seeds"
    );
}

// ---------------------------------------------------------------------------------------------
// LUT

/// CRC-32 (IEEE, reflected, as crc32fast computes it).
fn crc32(b: &[u8]) -> u32 {
    let mut table = [0u32; 256];
    for (i, e) in table.iter_mut().enumerate() {
        let mut c = i as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
        *e = c;
    }
    let mut c = 0xFFFF_FFFFu32;
    for &x in b {
        c = table[((c ^ x as u32) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

/// Re-seals the trailing CRC-32 over everything before it.
fn reseal(b: &mut [u8]) {
    if b.len() >= 16 {
        let n = b.len() - 4;
        let crc = crc32(&b[..n]);
        b[n..].copy_from_slice(&crc.to_le_bytes());
    }
}

fn lut_seeds() -> Vec<Vec<u8>> {
    let shipped = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../planner/data/default.lut"
    ))
    .expect("the shipped LUT planner/data/default.lut");
    let grid = ActionGrid {
        heights_m: vec![0.01, 0.015],
        angles_deg: vec![0.0, 90.0, 180.0],
    };
    let small = planner::standin::lut(&DoughShape::ball(300e-6, 8), 3, &grid).to_bytes();
    vec![small, shipped]
}

/// Accepted: the LUT parses.
fn lut_target(b: &[u8]) -> bool {
    let Ok(lut) = Lut::from_bytes(b) else {
        return false;
    };
    let _ = lut.header.grid.validate();
    let _ = lut.by_state();
    let _ = lut.expect_grid(lut.header.n_radii, &ActionGrid::default());
    let _ = Lut::from_bytes(&lut.to_bytes()).expect("a parsed LUT re-serialises");
    true
}

#[test]
fn fuzz_lut_from_bytes() {
    let seeds = lut_seeds();
    assert!(
        seeds.iter().all(|s| {
            let mut c = s.clone();
            reseal(&mut c);
            &c == s
        }),
        "the harness's CRC-32 matches the LUT's"
    );
    let r = fuzz(
        "lut",
        &seeds,
        false,
        iters(10_000),
        |rng, m| {
            if rng.chance(2) {
                reseal(m)
            }
        },
        lut_target,
    );
    assert_clean("lut", r);
}

// ---------------------------------------------------------------------------------------------
// Hardware map

#[test]
fn fuzz_hardware_map_toml() {
    let robot = rodyman_urdf();
    let seeds = vec![DEFAULT_MAP_TOML.as_bytes().to_vec()];
    let r = fuzz(
        "hwmap",
        &seeds,
        true,
        iters(20_000),
        |_, _| {},
        |b| {
            let s = String::from_utf8_lossy(b);
            // Accepted: the map parses and validates.
            HardwareMap::from_toml_str(&s).is_ok_and(|map| map.validate(&robot).is_ok())
        },
    );
    assert_clean("hwmap", r);
}

// ---------------------------------------------------------------------------------------------
// URDF

const TINY_URDF: &str = r#"<robot name="tiny">
  <link name="base_link"/>
  <link name="l1"/>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="tip"/>
    <origin xyz="0.2 0 0" rpy="0 1.57 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.1" effort="1" velocity="1"/></joint>
</robot>"#;

/// Accepted: the URDF parses.
fn urdf_target(b: &[u8], map: &HardwareMap) -> bool {
    let s = String::from_utf8_lossy(b);
    let Ok(robot) = parse_urdf(&s, "<fuzz>") else {
        return false;
    };
    for tip in [LEFT_GRASP_LINK, RIGHT_GRASP_LINK] {
        if let Ok(c) = Chain::<9>::from_urdf(&robot, BASE_LINK, tip) {
            let mid = nalgebra::SVector::<f64, 9>::from_fn(|i, _| {
                let l = &c.limits()[i];
                0.5 * (l.lower + l.upper)
            });
            let _ = c.fk_jacobian(&nalgebra::SVector::<f64, 9>::zeros());
            let _ = c.fk_jacobian(&mid);
        }
    }
    if let Ok(c) = Chain::<4>::from_urdf(&robot, BASE_LINK, CAMERA_OPTICAL_LINK) {
        let _ = c.fk(&nalgebra::SVector::<f64, 4>::zeros());
    }
    for tip in ["tip", LEFT_GRASP_LINK] {
        if let Ok(c) = DynChain::from_urdf(&robot, BASE_LINK, tip) {
            let _ = c.fk_jacobian(&vec![0.0; c.dof()]);
            let _ = c.fk(&[]);
        }
    }
    let _ = map.validate(&robot);
    true
}

#[test]
fn fuzz_urdf_loading() {
    let map = HardwareMap::default_map();
    let seeds = vec![
        RODYMAN_URDF.as_bytes().to_vec(),
        TINY_URDF.as_bytes().to_vec(),
    ];
    let r = fuzz(
        "urdf",
        &seeds,
        true,
        iters(8000),
        |_, _| {},
        |b| urdf_target(b, &map),
    );
    assert_clean("urdf", r);
}

// ---------------------------------------------------------------------------------------------
// CAN frames

/// Input layout: a header byte (bit 0: FD, bit 1: 29-bit id), the id (2 bytes LE masked to 11
/// bits, or 4 bytes LE masked to 29 bits), a length byte (mod 65), then the payload bytes. The id
/// format has its own bit, so every 11-bit id is reachable, the drives' SYNC (0x080), EMCY
/// (0x081-0x0FF) and TPDO1 (0x181-0x1FF) included.
fn frame_of(b: &[u8]) -> Option<CanFrame> {
    let (&header, rest) = b.split_first()?;
    let (id, rest) = if header & 2 != 0 {
        let (id, rest) = rest.split_at_checked(4)?;
        (
            u32::from_le_bytes([id[0], id[1], id[2], id[3]]) & 0x1FFF_FFFF,
            rest,
        )
    } else {
        let (id, rest) = rest.split_at_checked(2)?;
        (u32::from(u16::from_le_bytes([id[0], id[1]])) & 0x7FF, rest)
    };
    let (&len, rest) = rest.split_first()?;
    let mut f = CanFrame {
        id,
        len: len % 65,
        data: [0; 64],
        fd: header & 1 != 0,
    };
    let n = rest.len().min(64);
    f.data[..n].copy_from_slice(&rest[..n]);
    Some(f)
}

/// The input `frame_of` reads back as `f` (11-bit ids; the codec sends no others).
fn bytes_of(f: &CanFrame) -> Vec<u8> {
    let mut v = vec![f.fd as u8];
    v.extend_from_slice(&(f.id as u16).to_le_bytes());
    v.push(f.len);
    v.extend_from_slice(f.payload());
    v
}

#[test]
fn the_can_input_layout_reaches_every_frame_the_drives_send() {
    use rt_control::can::codec::Message;
    let seeds = can_seeds();
    let decoded: Vec<Message> = seeds
        .iter()
        .filter_map(|b| frame_of(b))
        .filter_map(|f| decode(&f).ok())
        .collect();
    let has = |p: fn(&Message) -> bool| decoded.iter().any(p);
    assert!(
        has(|m| matches!(m, Message::Sync { .. })),
        "no SYNC seed decodes"
    );
    assert!(
        has(|m| matches!(m, Message::Emcy { .. })),
        "no EMCY seed decodes"
    );
    assert!(
        has(|m| matches!(m, Message::Tpdo1 { .. })),
        "no TPDO1 seed decodes"
    );
    assert!(
        has(|m| matches!(m, Message::Rpdo1 { .. })),
        "no RPDO1 seed decodes"
    );
    assert!(
        has(|m| matches!(m, Message::Nmt { .. })),
        "no NMT seed decodes"
    );
    assert!(
        has(|m| matches!(m, Message::Heartbeat { .. })),
        "no heartbeat seed decodes"
    );
    // The layout reads back what it wrote, and a 29-bit id reaches the codec as such.
    let mut f = CanFrame::EMPTY;
    f.id = 0x181;
    f.len = 8;
    f.fd = true;
    f.data[..8].copy_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8]);
    assert_eq!(frame_of(&bytes_of(&f)), Some(f));
    let ext = frame_of(&[2, 0x81, 0x01, 0x00, 0x10, 0]).unwrap();
    assert_eq!(ext.id, 0x1000_0181);
    assert!(decode(&ext).is_err(), "a 29-bit id is not one of ours");
}

fn can_seeds() -> Vec<Vec<u8>> {
    // Valid frames of every kind the codec knows, from the codec's own encoder.
    let mut seeds = Vec::new();
    let mut ids: Vec<u32> = vec![0x000, 0x080];
    for node in [1u32, 5, 127] {
        ids.extend([0x080 + node, 0x180 + node, 0x200 + node, 0x700 + node]);
    }
    for id in ids {
        for len in [0u8, 1, 2, 6, 8, 12, 64] {
            for fd in [false, true] {
                let mut f = CanFrame::EMPTY;
                f.id = id;
                f.len = len;
                f.fd = fd;
                for (i, d) in f.data.iter_mut().enumerate().take(len as usize) {
                    *d = (i as u8).wrapping_mul(37) ^ 0x5A;
                }
                if let Ok(m) = decode(&f) {
                    if let Ok(e) = encode(&m, fd) {
                        seeds.push(bytes_of(&e));
                    }
                }
                seeds.push(bytes_of(&f));
            }
        }
    }
    // And one encoding of every message kind, NMT and heartbeats included (their payloads are
    // not the byte pattern above).
    use rt_control::can::codec::{Emcy, Message, NmtCommand, NmtState, Rpdo1, Tpdo1};
    let mut messages = vec![
        Message::Sync { counter: None },
        Message::Sync { counter: Some(7) },
    ];
    for node in [0u8, 1, 127] {
        for command in [
            NmtCommand::Start,
            NmtCommand::Stop,
            NmtCommand::EnterPreOperational,
            NmtCommand::ResetNode,
            NmtCommand::ResetCommunication,
        ] {
            messages.push(Message::Nmt { command, node });
        }
    }
    for node in [1u8, 64, 127] {
        messages.push(Message::Emcy {
            node,
            emcy: Emcy {
                error_code: 0x2310,
                error_register: 1,
                manufacturer: [1, 2, 3, 4, 5],
            },
        });
        messages.push(Message::Rpdo1 {
            node,
            pdo: Rpdo1 {
                controlword: 0x000F,
                target_position: -123_456,
            },
        });
        messages.push(Message::Tpdo1 {
            node,
            pdo: Tpdo1 {
                statusword: 0x0627,
                position: 987_654,
                velocity: -321,
            },
        });
        for state in [
            NmtState::BootUp,
            NmtState::Stopped,
            NmtState::Operational,
            NmtState::PreOperational,
        ] {
            messages.push(Message::Heartbeat { node, state });
        }
    }
    for m in messages {
        for fd in [false, true] {
            let f = encode(&m, fd).unwrap_or_else(|e| panic!("encoding {m:?}: {e}"));
            seeds.push(bytes_of(&f));
        }
    }
    seeds
}

#[test]
fn fuzz_can_frame_decode() {
    let seeds = can_seeds();
    let r = fuzz(
        "can",
        &seeds,
        false,
        iters(200_000),
        |_, _| {},
        |b| {
            let Some(f) = frame_of(b) else {
                return false;
            };
            let Ok(m) = decode(&f) else {
                return false;
            };
            // What decodes re-encodes, and the encoding decodes to the same message.
            if let Ok(e) = encode(&m, f.fd) {
                assert_eq!(decode(&e), Ok(m), "re-decoding {f:?}");
            }
            true
        },
    );
    assert_clean("can", r);
}

// ---------------------------------------------------------------------------------------------
// DoughState / target JSON and target specs

/// Accepted: a valid DoughShape or target.
fn dough_target(b: &[u8], dir: &std::path::Path, k: &std::cell::Cell<u64>) -> bool {
    let s = String::from_utf8_lossy(b);
    let mut accepted = false;
    if let Ok(d) = serde_json::from_str::<DoughShape>(&s) {
        if d.validate().is_ok() {
            accepted = true;
            let _ = d.area();
            let _ = d.volume();
            let _ = d.boundary();
            let _ = d.radius_at(0.3);
            let _ = d.contains([0.01, 0.02]);
            let _ = d.local();
            // What the planner does first with a target or an observation: the cost model of
            // eq. 9.12 on the plate grid, both ways round.
            let plate = hw_config::plate::PlateConfig::default();
            let disk = DoughShape::disk([0.0, 0.0], 0.08, d.radii.len(), 0.012);
            if let Ok(m) = planner::cost::CostModel::new(&plate, &d, Default::default()) {
                let _ = m.cost(&disk);
            }
            if let Ok(m) = planner::cost::CostModel::new(&plate, &disk, Default::default()) {
                let _ = m.cost(&d);
            }
        }
    }
    // The same text as a target spec, and (every 16th input) as a STATE.json file.
    if !s.contains('/') {
        accepted |= planner::target::parse_state(&s, 36, 300e-6, 0.012).is_ok();
    }
    k.set(k.get() + 1);
    if k.get().is_multiple_of(16) {
        let p = dir.join("state.json");
        std::fs::write(&p, b).expect("temp file");
        let _ = planner::target::parse_state(p.to_str().expect("utf-8 temp path"), 36, 300e-6, 0.0);
    }
    accepted
}

#[test]
fn fuzz_dough_state_and_target_json() {
    let n = 36;
    let shapes = [
        DoughShape::ball(300e-6, n),
        DoughShape::disk([0.01, -0.02], 0.08, n, 0.012),
        DoughShape::ellipse([0.0, 0.0], 0.12, 0.08, 0.5, 12, 0.01),
    ];
    let mut seeds: Vec<Vec<u8>> = shapes
        .iter()
        .map(|s| serde_json::to_vec(s).unwrap())
        .collect();
    for spec in [
        "ball",
        "circle:0.16",
        "ellipse:0.24x0.16@30",
        "ellipse:0.2X0.1@-45",
    ] {
        seeds.push(spec.as_bytes().to_vec());
    }
    let dir = tempfile::tempdir().unwrap();
    let k = std::cell::Cell::new(0);
    let r = fuzz(
        "dough",
        &seeds,
        true,
        iters(20_000),
        |_, _| {},
        |b| dough_target(b, dir.path(), &k),
    );
    assert_clean("dough", r);
}

#[test]
fn the_mutator_is_deterministic_and_changes_its_input() {
    let seeds = vec![b"circle:0.16".to_vec(), b"ellipse:0.24x0.16@30".to_vec()];
    let run = |s| {
        let mut r = Rng(s);
        (0..50)
            .map(|_| mutant(&mut r, &seeds, true))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8));
    assert!(run(7).iter().any(|m| !seeds.contains(m)));
}
