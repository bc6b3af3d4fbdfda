//! The hardware map: CAN buses, drives (joint to drive, encoder and gear, limits), plate and camera
//! geometry, rolling-pin geometry, controller gains, real-time settings and the rolling-pin path
//! parameters, read from TOML. The default lives in `hw_config/config/rodyman.toml` and is embedded.
//!
//! Every process loads the same map: `rt_control` (drives, gains, rt), the drive emulator (drives,
//! buses), the planner (plate_in_base, pin_path, rolling_pin), perception and the plant (plate,
//! camera, dough). [`HardwareMap::validate`] checks it against the URDF and the bus budget; its
//! errors name the entry and its line in the file.
//!
//! Bus load (DESIGN.md section 5). Per cycle each bus carries exactly what rt_control's CAN codec
//! sends and the drives answer: one SYNC with its counter ([`SYNC_BYTES`]) and, per drive, one
//! RPDO1 ([`RPDO1_BYTES`], to the drive) and one TPDO1 ([`TPDO1_BYTES`], from it), each as a CAN FD
//! frame with bit-rate switch on an FD bus and a classical frame otherwise. The `[pdo]` table of a
//! map can only repeat that layout ([`PdoLayout`]): the codec does not read it, so a table that
//! said otherwise would budget frames the buses do not carry. Frame lengths, standard 11-bit
//! identifiers:
//!
//! * classical CAN, `n` data bytes: `47 + 8n` bits (SOF, id, RTR, IDE, r0, DLC, data, CRC 15, CRC
//!   delimiter, ACK slot and delimiter, EOF 7, intermission 3) plus worst-case stuff bits
//!   `floor((34 + 8n - 1) / 4)` over the `34 + 8n` stuffed bits (SOF to CRC);
//! * CAN FD with bit-rate switch, `n` bytes padded to the next FD length `L`: at the nominal rate the
//!   arbitration phase (SOF, id, RRS, IDE, FDF, res, BRS: 17 bits + 4 worst-case stuff bits) and the
//!   tail (CRC delimiter, ACK, ACK delimiter, EOF, intermission: 13 bits); at the data rate ESI, DLC,
//!   `8L` data bits with their worst-case dynamic stuff bits, the stuff count (4) and CRC (17 bits
//!   up to 16 bytes, else 21) with their fixed stuff bits (6, or 7).
//!
//! load = (sum of frame times per cycle) / period. With these frames (RPDO 6 bytes: controlword +
//! target position; TPDO 8 bytes: statusword + actual position + velocity i16; SYNC 1 byte) a
//! 1 Mbit/s classical bus at 1 kHz carries 3 axes at 67.3 % without stuffing but 81.5 % at
//! worst-case stuffing, so 2 axes (56.5 %) is the safe figure; CAN FD at 1/5 Mbit/s carries 6 axes
//! at worst case (69.8 %, just under the limit; 5 axes 58.9 %). Validation uses the worst case and
//! refuses more than [`MAX_BUS_LOAD`].

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{toml_error, ConfigError};
use crate::plate::{CameraConfig, DoughConfig, PlateConfig};

/// The embedded default map.
pub const DEFAULT_MAP_TOML: &str = include_str!("../config/rodyman.toml");

/// Highest accepted worst-case bus load (DESIGN.md section 5).
pub const MAX_BUS_LOAD: f64 = 0.70;

/// Payload bytes of RPDO1, the one frame rt_control sends each drive per cycle: controlword u16 +
/// target position i32. The bus budget is only right while rt_control's codec
/// (`rt_control::can::codec`) and the DBC send exactly this; rt_control's test
/// `bus_model_matches_codec` checks the encoded frames against these constants.
pub const RPDO1_BYTES: u8 = 6;

/// Payload bytes of TPDO1, the one frame each drive answers per cycle: statusword u16 + actual
/// position i32 + actual velocity i16 (see [`RPDO1_BYTES`] for why it is fixed here).
pub const TPDO1_BYTES: u8 = 8;

/// Payload bytes of the SYNC rt_control sends on every bus once per cycle: the CiA 301 counter
/// (1..=240) the drives echo in their statusword.
pub const SYNC_BYTES: u8 = 1;

/// One CAN bus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusConfig {
    /// Name drives refer to (also the shared-memory stand-in's service suffix).
    pub name: String,
    /// SocketCAN interface (`can0`, `vcan0`, ...).
    pub interface: String,
    /// Nominal (arbitration) bit rate, bit/s.
    pub bitrate: u32,
    /// CAN FD with bit-rate switch.
    #[serde(default)]
    pub fd: bool,
    /// CAN FD data-phase bit rate, bit/s (required when `fd`).
    #[serde(default)]
    pub data_bitrate: Option<u32>,
}

/// One drive: the joint it moves, where it sits on the bus, how its counts map to the joint.
///
/// Joint position and motor encoder counts: `counts = round(sign * gear_ratio * counts_per_rad *
/// (q - offset))`, i.e. `offset` is the joint angle at encoder count 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveConfig {
    /// URDF joint name.
    pub joint: String,
    /// Bus name (one of [`HardwareMap::buses`]).
    pub bus: String,
    /// CANopen node id, 1..=127, unique per bus.
    pub node_id: u8,
    /// Motor encoder counts per motor radian.
    pub counts_per_rad: f64,
    /// Motor radians per joint radian.
    pub gear_ratio: f64,
    /// +1 or -1: direction of the motor relative to the URDF joint axis.
    pub sign: i8,
    /// Joint angle at encoder count 0, rad.
    pub offset: f64,
    /// Lower joint position limit enforced by the stack, rad (inside the URDF's).
    pub lower: f64,
    /// Upper joint position limit, rad.
    pub upper: f64,
    /// Joint velocity limit, rad/s (at most the URDF's).
    pub max_velocity: f64,
    /// Joint acceleration limit, rad/s^2.
    pub max_acceleration: f64,
}

impl DriveConfig {
    /// Joint counts per joint radian, with sign.
    pub fn counts_per_joint_rad(&self) -> f64 {
        f64::from(self.sign) * self.gear_ratio * self.counts_per_rad
    }

    /// Target position in encoder counts for joint position `q` (saturated to i32).
    pub fn joint_to_counts(&self, q: f64) -> i32 {
        let c = ((q - self.offset) * self.counts_per_joint_rad()).round();
        // `as` saturates and maps NaN to 0; callers refuse NaN references before this point.
        c as i32
    }

    /// Joint position for encoder counts `c`.
    pub fn counts_to_joint(&self, c: i32) -> f64 {
        self.offset + f64::from(c) / self.counts_per_joint_rad()
    }
}

/// Frames per drive and cycle (see the module docs). The layout is the CAN codec's and nothing
/// reads it from the map: validation accepts a `[pdo]` table only when it equals
/// [`PdoLayout::default`] (RPDO1 [`RPDO1_BYTES`], TPDO1 [`TPDO1_BYTES`], one SYNC), so that a map
/// cannot shrink the bus budget below what is sent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdoLayout {
    /// Payload bytes of each frame sent to a drive every cycle (RPDO1: controlword u16 + target
    /// position i32 = 6).
    pub rpdo_bytes: Vec<u8>,
    /// Payload bytes of each frame a drive answers every cycle (TPDO1: statusword u16 + actual
    /// position i32 + velocity i16 = 8).
    pub tpdo_bytes: Vec<u8>,
    /// One SYNC ([`SYNC_BYTES`] of counter) per bus and cycle.
    pub sync: bool,
}

impl Default for PdoLayout {
    /// What rt_control's codec sends.
    fn default() -> Self {
        PdoLayout {
            rpdo_bytes: vec![RPDO1_BYTES],
            tpdo_bytes: vec![TPDO1_BYTES],
            sync: true,
        }
    }
}

/// A pose given as position and URDF-style roll, pitch, yaw (fixed axes x, y, z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    /// Position, metres.
    pub xyz: [f64; 3],
    /// Roll, pitch, yaw, radians.
    pub rpy: [f64; 3],
}

impl PoseConfig {
    /// The pose as an isometry.
    pub fn isometry(&self) -> Isometry3<f64> {
        let [x, y, z] = self.xyz;
        let [r, p, yaw] = self.rpy;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(r, p, yaw),
        )
    }
}

/// The rolling pin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RollingPinConfig {
    /// Length of the rolling cylinder, metres.
    pub length: f64,
    /// Radius, metres.
    pub radius: f64,
    /// Distance between the two holding points (grasp frames), metres, along the pin axis.
    pub grip_separation: f64,
}

/// Gains of the bimanual CLIK (DESIGN.md section 4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsConfig {
    /// Absolute pin position error gain, 1/s.
    pub clik_position_gain: f64,
    /// Absolute pin orientation error gain, 1/s.
    pub clik_orientation_gain: f64,
    /// Relative hand pose error gain, 1/s.
    pub relative_gain: f64,
    /// Largest damping factor of the damped least squares.
    pub damping_max: f64,
    /// Smallest singular value below which damping starts.
    pub singular_threshold: f64,
    /// Null-space joint-limit avoidance gain.
    pub joint_limit_gain: f64,
    /// Null-space natural-posture gain.
    pub posture_gain: f64,
    /// Natural posture of the 16 CLIK joints (order of [`crate::model::JOINT_NAMES`]), rad.
    pub posture: [f64; 16],
}

/// Real-time loop settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtConfig {
    /// Control period, microseconds (1000: 1 kHz).
    pub period_us: u32,
    /// SCHED_FIFO priority.
    pub priority: i32,
    /// CPU to pin the loop thread to.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Consecutive overruns that make a fault.
    pub max_consecutive_overruns: u32,
    /// Cycles without drive feedback that make a fault.
    pub feedback_timeout_cycles: u32,
    /// Cycles past the end of the received ToolPath before a hold and controlled stop.
    pub tool_path_stale_cycles: u32,
    /// Joint deceleration of a controlled stop, rad/s^2.
    pub stop_deceleration: f64,
    /// Point in the plate frame D the camera looks at (neck target), metres.
    pub neck_target_in_plate: [f64; 3],
}

/// Rolling-pin path parameters (chapter 9.6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PinPathConfig {
    /// Pin midpoint at the ready pose, in D, metres.
    pub ready_position_in_plate: [f64; 3],
    /// Pin midpoint after an action, in D, metres.
    pub final_position_in_plate: [f64; 3],
    /// Height above the dough for the connecting moves, metres.
    pub clearance: f64,
    /// Speed along a rolling primitive, m/s.
    pub primitive_speed: f64,
    /// Largest velocity [linear m/s, angular rad/s].
    pub max_velocity: [f64; 2],
    /// Largest acceleration [linear, angular].
    pub max_acceleration: [f64; 2],
    /// Largest jerk [linear, angular].
    pub max_jerk: [f64; 2],
    /// How far beyond the dough edge a primitive starts and ends, metres.
    pub pass_margin: f64,
}

/// The whole hardware map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HardwareMap {
    /// Calibrated URDF to use instead of the embedded model (relative paths are relative to the
    /// map file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub urdf: Option<PathBuf>,
    /// CAN buses.
    pub buses: Vec<BusConfig>,
    /// Drives, one per actuated joint.
    pub drives: Vec<DriveConfig>,
    /// Frames per drive and cycle.
    #[serde(default)]
    pub pdo: PdoLayout,
    /// The plate.
    #[serde(default)]
    pub plate: PlateConfig,
    /// The head camera.
    #[serde(default)]
    pub camera: CameraConfig,
    /// The default dough.
    #[serde(default)]
    pub dough: DoughConfig,
    /// Where the plate frame D sits in base_link.
    pub plate_in_base: PoseConfig,
    /// The rolling pin.
    pub rolling_pin: RollingPinConfig,
    /// CLIK gains.
    pub gains: GainsConfig,
    /// Real-time loop.
    pub rt: RtConfig,
    /// Rolling-pin path.
    pub pin_path: PinPathConfig,
    /// Where the map came from and its text, for error lines (not part of the file).
    #[serde(skip)]
    source: Source,
}

#[derive(Debug, Clone, PartialEq, Default)]
struct Source {
    /// File name or `<embedded>`; empty for a map built in code.
    origin: String,
    text: Option<String>,
    dir: Option<PathBuf>,
}

/// Load of one bus at the control rate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BusLoad {
    /// Bus name.
    pub name: String,
    /// Interface.
    pub interface: String,
    /// CAN FD.
    pub fd: bool,
    /// Joints of the drives on the bus.
    pub drives: Vec<String>,
    /// Frames per cycle.
    pub frames_per_cycle: usize,
    /// Worst-case (stuffed) bus time per cycle expressed in nominal bit times.
    pub bits_per_cycle: f64,
    /// Worst-case load fraction (what validation checks).
    pub load: f64,
    /// Load without stuff bits, for comparison with figures that ignore stuffing.
    pub load_unstuffed: f64,
}

/// Bits of a classical CAN frame with `n` data bytes (standard id); with or without worst-case
/// stuff bits.
pub fn classical_frame_bits(n: u8, worst_case_stuffing: bool) -> u32 {
    let n = u32::from(n.min(8));
    let base = 47 + 8 * n;
    if worst_case_stuffing {
        base + (34 + 8 * n - 1) / 4
    } else {
        base
    }
}

/// CAN FD payload length a frame of `n` bytes is padded to.
pub fn fd_padded_len(n: u8) -> u8 {
    const LENS: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
    LENS.iter().copied().find(|&l| l >= n).unwrap_or(64)
}

/// Bits of a CAN FD frame (bit-rate switch) with `n` data bytes: (bits at the nominal rate, bits at
/// the data rate).
pub fn fd_frame_bits(n: u8, worst_case_stuffing: bool) -> (u32, u32) {
    let l = u32::from(fd_padded_len(n));
    let (crc, fixed_stuff) = if l <= 16 { (17, 6) } else { (21, 7) };
    let arb_stuff = if worst_case_stuffing { 4 } else { 0 };
    let nominal = 17 + arb_stuff + 13;
    // Dynamic stuffing runs from SOF to the end of the data field (22 + 8L bits); the part not
    // already counted in the arbitration phase falls in the data phase.
    let data_stuff = if worst_case_stuffing {
        (22 + 8 * l - 1) / 4 - 4
    } else {
        0
    };
    let data = 1 + 4 + 8 * l + data_stuff + 4 + crc + fixed_stuff;
    (nominal, data)
}

impl BusConfig {
    /// Seconds a data frame of `n` bytes occupies this bus.
    pub fn frame_time(&self, n: u8, worst_case_stuffing: bool) -> f64 {
        let nominal = f64::from(self.bitrate.max(1));
        if self.fd {
            let data = f64::from(self.data_bitrate.unwrap_or(self.bitrate).max(1));
            let (a, d) = fd_frame_bits(n, worst_case_stuffing);
            f64::from(a) / nominal + f64::from(d) / data
        } else {
            f64::from(classical_frame_bits(n, worst_case_stuffing)) / nominal
        }
    }

    /// Seconds of the SYNC rt_control sends: [`SYNC_BYTES`] of counter, an FD frame on an FD bus
    /// like every frame of the codec.
    pub fn sync_time(&self, worst_case_stuffing: bool) -> f64 {
        self.frame_time(SYNC_BYTES, worst_case_stuffing)
    }
}

fn find_line(text: &str, from_line: usize, pred: impl Fn(&str) -> bool) -> Option<usize> {
    text.lines()
        .enumerate()
        .skip(from_line.saturating_sub(1))
        .find(|(_, l)| pred(l.trim()))
        .map(|(i, _)| i + 1)
}

/// Line (1-based) of the `k`-th `[[table]]` header.
fn nth_table_line(text: &str, table: &str, k: usize) -> Option<usize> {
    let header = format!("[[{table}]]");
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.trim().starts_with(&header))
        .nth(k)
        .map(|(i, _)| i + 1)
}

/// One validation finding.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The entry, e.g. `drives[3] (arm_left_2_joint)`.
    pub entry: String,
    /// 1-based line in the map text, when known.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl HardwareMap {
    /// The embedded default map, parsed.
    pub fn default_map() -> Self {
        // Embedded at build time and parsed and validated by unit tests.
        Self::parse(DEFAULT_MAP_TOML, "<embedded rodyman.toml>", None)
            .expect("embedded rodyman.toml parses")
    }

    /// Parses map text (errors say `<string>`).
    pub fn from_toml_str(s: &str) -> Result<Self, ConfigError> {
        Self::parse(s, "<string>", None)
    }

    /// Reads and parses a map file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(
            &text,
            &path.display().to_string(),
            path.parent().map(Path::to_path_buf),
        )
    }

    /// The map at `path`, or the embedded one when `None`, checked against its robot model:
    /// what every command that drives, simulates or plans for the robot starts from, so that a
    /// bad value is refused by its key and line before anything runs (a negative stop
    /// deceleration, a drive on an unknown joint) instead of surfacing later as a wrong motion
    /// or an index out of bounds.
    pub fn load_validated(path: Option<&Path>) -> Result<Self, ConfigError> {
        let map = match path {
            Some(p) => Self::load(p)?,
            None => Self::default_map(),
        };
        map.validate(&map.robot()?)?;
        Ok(map)
    }

    fn parse(text: &str, origin: &str, dir: Option<PathBuf>) -> Result<Self, ConfigError> {
        let mut map: HardwareMap =
            toml::from_str(text).map_err(|e: toml::de::Error| toml_error(origin, text, &e))?;
        map.source = Source {
            origin: origin.to_string(),
            text: Some(text.to_string()),
            dir,
        };
        Ok(map)
    }

    /// Serialises the map to TOML (without its origin).
    pub fn to_toml_string(&self) -> String {
        // Every field is a plain number, string, array or table: serialisation cannot fail.
        toml::to_string(self).expect("hardware map serialises")
    }

    /// Where the map came from (file name, `<embedded ...>`, `<string>`, or empty).
    pub fn origin(&self) -> &str {
        &self.source.origin
    }

    /// The robot model this map is for: its `urdf` file (relative to the map file) or the
    /// embedded RoDyMan model.
    pub fn robot(&self) -> Result<urdf_rs::Robot, ConfigError> {
        match &self.urdf {
            None => Ok(crate::model::rodyman_urdf()),
            Some(p) => {
                let path = match (&self.source.dir, p.is_relative()) {
                    (Some(dir), true) => dir.join(p),
                    _ => p.clone(),
                };
                crate::model::load_urdf(&path)
            }
        }
    }

    /// The drive of `joint`.
    pub fn drive_for_joint(&self, joint: &str) -> Option<&DriveConfig> {
        self.drives.iter().find(|d| d.joint == joint)
    }

    /// The drives in the order of [`crate::model::JOINT_NAMES`] (None where a joint has no drive).
    pub fn drives_in_joint_order(&self) -> [Option<&DriveConfig>; 18] {
        std::array::from_fn(|i| self.drive_for_joint(crate::model::JOINT_NAMES[i]))
    }

    /// The bus called `name`.
    pub fn bus(&self, name: &str) -> Option<&BusConfig> {
        self.buses.iter().find(|b| b.name == name)
    }

    /// Control period in seconds.
    pub fn period(&self) -> f64 {
        f64::from(self.rt.period_us) * 1e-6
    }

    /// Each bus's load at the control rate (module docs: formula).
    pub fn bus_loads(&self) -> Vec<BusLoad> {
        let period = self.period().max(1e-9);
        self.buses
            .iter()
            .map(|b| {
                let drives: Vec<String> = self
                    .drives
                    .iter()
                    .filter(|d| d.bus == b.name)
                    .map(|d| d.joint.clone())
                    .collect();
                // The codec's frames, not the map's `[pdo]` table: validation refuses a table
                // that differs, and the figures must stay true for the map being refused.
                let pdo = PdoLayout::default();
                let per_drive = |worst: bool| -> f64 {
                    pdo.rpdo_bytes
                        .iter()
                        .chain(pdo.tpdo_bytes.iter())
                        .map(|&n| b.frame_time(n, worst))
                        .sum()
                };
                let n_drives = drives.len() as f64;
                let time = |worst: bool| -> f64 {
                    let sync = if pdo.sync { b.sync_time(worst) } else { 0.0 };
                    sync + n_drives * per_drive(worst)
                };
                let worst = time(true);
                let frames = usize::from(pdo.sync)
                    + drives.len() * (pdo.rpdo_bytes.len() + pdo.tpdo_bytes.len());
                BusLoad {
                    name: b.name.clone(),
                    interface: b.interface.clone(),
                    fd: b.fd,
                    frames_per_cycle: frames,
                    drives,
                    bits_per_cycle: worst * f64::from(b.bitrate),
                    load: worst / period,
                    load_unstuffed: time(false) / period,
                }
            })
            .collect()
    }

    fn drive_entry(&self, i: usize) -> (String, Option<usize>) {
        let d = &self.drives[i];
        let line = self.source.text.as_deref().and_then(|t| {
            nth_table_line(t, "drives", i).or_else(|| {
                find_line(t, 1, |l| {
                    l.starts_with("joint") && l.contains(&format!("\"{}\"", d.joint))
                })
            })
        });
        (format!("drives[{i}] ({})", d.joint), line)
    }

    /// Line of `key` inside the `i`-th drive table, else the table's header line.
    fn drive_key_line(&self, i: usize, key: &str) -> Option<usize> {
        let (_, header) = self.drive_entry(i);
        let text = self.source.text.as_deref()?;
        let start = header?;
        let next = nth_table_line(text, "drives", i + 1).unwrap_or(usize::MAX);
        find_line(text, start, |l| {
            l.split('=').next().map(str::trim) == Some(key)
        })
        .filter(|&l| l < next)
        .or(Some(start))
    }

    fn bus_entry(&self, i: usize) -> (String, Option<usize>) {
        let b = &self.buses[i];
        let line = self.source.text.as_deref().and_then(|t| {
            nth_table_line(t, "buses", i).or_else(|| {
                find_line(t, 1, |l| {
                    l.starts_with("name") && l.contains(&format!("\"{}\"", b.name))
                })
            })
        });
        (format!("buses[{i}] ({})", b.name), line)
    }

    fn table_line(&self, table: &str) -> Option<usize> {
        let t = self.source.text.as_deref()?;
        let header = format!("[{table}]");
        find_line(t, 1, |l| l.starts_with(&header))
    }

    /// Every problem of the map against `robot`, in file order of the checks (see
    /// [`HardwareMap::validate`]).
    pub fn problems(&self, robot: &urdf_rs::Robot) -> Vec<Problem> {
        let mut out = Vec::new();
        let mut push = |entry: String, line: Option<usize>, message: String| {
            out.push(Problem {
                entry,
                line,
                message,
            })
        };

        // Buses: unique names, sane rates.
        let mut bus_names: HashMap<&str, usize> = HashMap::new();
        for (i, b) in self.buses.iter().enumerate() {
            let (entry, line) = self.bus_entry(i);
            if let Some(&first) = bus_names.get(b.name.as_str()) {
                push(
                    entry.clone(),
                    line,
                    format!("bus name `{}` already used by buses[{first}]", b.name),
                );
            } else {
                bus_names.insert(&b.name, i);
            }
            if !(10_000..=1_000_000).contains(&b.bitrate) {
                push(
                    entry.clone(),
                    line,
                    format!("bitrate {} bit/s is outside 10 kbit/s..1 Mbit/s", b.bitrate),
                );
            }
            match (b.fd, b.data_bitrate) {
                (true, None) => push(
                    entry.clone(),
                    line,
                    "CAN FD bus without data_bitrate".into(),
                ),
                (true, Some(d)) if !(b.bitrate..=10_000_000).contains(&d) => push(
                    entry.clone(),
                    line,
                    format!(
                        "data_bitrate {d} bit/s must lie between the nominal bitrate and 10 Mbit/s"
                    ),
                ),
                (false, Some(_)) => push(
                    entry.clone(),
                    line,
                    "data_bitrate given on a classical (fd = false) bus".into(),
                ),
                _ => {}
            }
        }

        // Drives: known bus, node ids, conversion, limits inside the URDF's.
        let mut node_ids: HashMap<(&str, u8), usize> = HashMap::new();
        let mut joint_drive: HashMap<&str, usize> = HashMap::new();
        let urdf_joint = |name: &str| robot.joints.iter().find(|j| j.name == name);
        for (i, d) in self.drives.iter().enumerate() {
            let (entry, line) = self.drive_entry(i);
            if !bus_names.contains_key(d.bus.as_str()) {
                let known: Vec<&str> = self.buses.iter().map(|b| b.name.as_str()).collect();
                push(
                    entry.clone(),
                    self.drive_key_line(i, "bus").or(line),
                    format!("unknown bus `{}` (buses: {})", d.bus, known.join(", ")),
                );
            }
            if !(1..=127).contains(&d.node_id) {
                push(
                    entry.clone(),
                    self.drive_key_line(i, "node_id").or(line),
                    format!("node_id {} outside 1..=127", d.node_id),
                );
            }
            match node_ids.get(&(d.bus.as_str(), d.node_id)) {
                Some(&first) => push(
                    entry.clone(),
                    self.drive_key_line(i, "node_id").or(line),
                    format!(
                        "node_id {} on bus `{}` is already used by drives[{first}] ({})",
                        d.node_id, d.bus, self.drives[first].joint
                    ),
                ),
                None => {
                    node_ids.insert((&d.bus, d.node_id), i);
                }
            }
            if let Some(&first) = joint_drive.get(d.joint.as_str()) {
                push(
                    entry.clone(),
                    line,
                    format!("joint `{}` already has a drive: drives[{first}]", d.joint),
                );
            } else {
                joint_drive.insert(&d.joint, i);
            }
            if d.sign != 1 && d.sign != -1 {
                push(
                    entry.clone(),
                    self.drive_key_line(i, "sign").or(line),
                    format!("sign must be +1 or -1, not {}", d.sign),
                );
            }
            for (key, v) in [
                ("counts_per_rad", d.counts_per_rad),
                ("gear_ratio", d.gear_ratio),
                ("max_velocity", d.max_velocity),
                ("max_acceleration", d.max_acceleration),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    push(
                        entry.clone(),
                        self.drive_key_line(i, key).or(line),
                        format!("{key} must be positive and finite, not {v}"),
                    );
                }
            }
            if !(d.offset.is_finite()
                && d.lower.is_finite()
                && d.upper.is_finite()
                && d.lower < d.upper)
            {
                push(
                    entry.clone(),
                    self.drive_key_line(i, "lower").or(line),
                    format!(
                        "limits [{}, {}] and offset {} must be finite with lower < upper",
                        d.lower, d.upper, d.offset
                    ),
                );
            }
            match urdf_joint(&d.joint) {
                None => push(
                    entry.clone(),
                    self.drive_key_line(i, "joint").or(line),
                    format!("joint `{}` is not in URDF `{}`", d.joint, robot.name),
                ),

                Some(j) => {
                    use urdf_rs::JointType as T;
                    let actuated =
                        matches!(j.joint_type, T::Revolute | T::Continuous | T::Prismatic)
                            && j.mimic.is_none();
                    if !actuated {
                        push(
                            entry.clone(),
                            self.drive_key_line(i, "joint").or(line),
                            format!(
                                "joint `{}` is not an actuated joint of the URDF ({:?}{})",
                                d.joint,
                                j.joint_type,
                                if j.mimic.is_some() { ", mimic" } else { "" }
                            ),
                        );
                    } else if !crate::model::JOINT_NAMES.contains(&d.joint.as_str()) {
                        // A calibrated URDF may name other joints, but every process indexes its
                        // joint arrays by JOINT_NAMES: a drive elsewhere has no slot (rt_control's
                        // emulator gives it usize::MAX).
                        push(
                            entry.clone(),
                            self.drive_key_line(i, "joint").or(line),
                            format!(
                                "joint `{}` is not one of the stack's joints \
                                 (hw_config::model::JOINT_NAMES)",
                                d.joint
                            ),
                        );
                    } else {
                        let continuous = j.joint_type == T::Continuous;
                        if !continuous && d.lower < j.limit.lower - 1e-12 {
                            push(
                                entry.clone(),
                                self.drive_key_line(i, "lower"),
                                format!("lower {} is below the URDF's {}", d.lower, j.limit.lower),
                            );
                        }
                        if !continuous && d.upper > j.limit.upper + 1e-12 {
                            push(
                                entry.clone(),
                                self.drive_key_line(i, "upper"),
                                format!("upper {} is above the URDF's {}", d.upper, j.limit.upper),
                            );
                        }
                        if j.limit.velocity > 0.0 && d.max_velocity > j.limit.velocity + 1e-12 {
                            push(
                                entry.clone(),
                                self.drive_key_line(i, "max_velocity"),
                                format!(
                                    "max_velocity {} is above the URDF's {}",
                                    d.max_velocity, j.limit.velocity
                                ),
                            );
                        }
                    }
                }
            }
            // The whole range must be representable in i32 counts.
            let span = d.lower.abs().max(d.upper.abs()) + d.offset.abs();
            if (span * d.counts_per_joint_rad()).abs() >= f64::from(i32::MAX) {
                push(
                    entry.clone(),
                    self.drive_key_line(i, "counts_per_rad").or(line),
                    "joint range does not fit in 32-bit encoder counts".into(),
                );
            }
        }

        // Every actuated joint of the URDF has exactly one drive (duplicates reported above).
        let drives_line = nth_table_line(self.source.text.as_deref().unwrap_or(""), "drives", 0);
        for j in &robot.joints {
            use urdf_rs::JointType as T;
            let actuated = matches!(j.joint_type, T::Revolute | T::Continuous | T::Prismatic)
                && j.mimic.is_none();
            if actuated && !joint_drive.contains_key(j.name.as_str()) {
                push(
                    "drives".into(),
                    drives_line,
                    format!("actuated URDF joint `{}` has no drive", j.name),
                );
            }
        }

        // The frame layout is the codec's (module docs): a table that differs describes frames
        // that are never sent, and the budget computed from it would be fiction.
        let codec = PdoLayout::default();
        if self.pdo != codec {
            push(
                "pdo".into(),
                self.table_line("pdo"),
                format!(
                    "rpdo_bytes = {:?}, tpdo_bytes = {:?}, sync = {} is not what rt_control sends \
                     (rpdo_bytes = {:?}, tpdo_bytes = {:?}, sync = {}: RPDO1, TPDO1 and one SYNC \
                     per bus and cycle); the CAN codec fixes the layout, so give exactly that or \
                     omit the table",
                    self.pdo.rpdo_bytes,
                    self.pdo.tpdo_bytes,
                    self.pdo.sync,
                    codec.rpdo_bytes,
                    codec.tpdo_bytes,
                    codec.sync
                ),
            );
        }

        // Bus load; meaningless without a period (the period's own problem is reported below,
        // and would otherwise come after every bus at "47940000 % at 1000000 Hz").
        for (i, l) in self.bus_loads().iter().enumerate() {
            if l.load > MAX_BUS_LOAD && self.rt.period_us > 0 {
                let (entry, line) = self.bus_entry(i);
                push(
                    entry,
                    line,
                    format!(
                        "worst-case load {:.1} % at {} Hz exceeds {:.0} % ({} drives: {})",
                        100.0 * l.load,
                        1e6 / f64::from(self.rt.period_us.max(1)),
                        100.0 * MAX_BUS_LOAD,
                        l.drives.len(),
                        l.drives.join(", ")
                    ),
                );
            }
        }

        // Scalars that would make the controller or the path meaningless.
        if self.rt.period_us == 0 {
            push(
                "rt.period_us".into(),
                self.table_line("rt"),
                "period must be positive".into(),
            );
        }
        let pin = &self.rolling_pin;
        if !(pin.radius.is_finite()
            && pin.radius > 0.0
            && pin.grip_separation.is_finite()
            && pin.grip_separation > 0.0
            && pin.length.is_finite()
            && pin.length > pin.grip_separation * 0.5)
        {
            push("rolling_pin".into(), self.table_line("rolling_pin"), format!("needs a finite radius > 0, grip_separation > 0 and a length that spans the grip (radius {}, length {}, grip_separation {})", pin.radius, pin.length, pin.grip_separation));
        }
        out.extend(self.value_problems());
        out
    }

    /// Line of `key` in the `[table]` (dotted for nested tables, e.g. `plate.dough_hsv`), else the
    /// table's header line, else `None` (a table left to its defaults has no line).
    fn key_line(&self, table: &str, key: &str) -> Option<usize> {
        let text = self.source.text.as_deref()?;
        let start = self.table_line(table)?;
        text.lines()
            .enumerate()
            .skip(start)
            .take_while(|(_, l)| !l.trim_start().starts_with('['))
            .find(|(_, l)| l.split('=').next().map(str::trim) == Some(key))
            .map(|(i, _)| i + 1)
            .or(Some(start))
    }

    /// The plain numbers outside the drive and bus tables: each must be what the process that
    /// reads it can use, or it is refused by its key (`table.key`) and line. A NaN, an infinity
    /// or a wrong sign here would otherwise reach the 1 kHz loop, the path generator, perception
    /// or the plant, which trust the map.
    fn value_problems(&self) -> Vec<Problem> {
        let mut out = Vec::new();
        let mut bad = |table: &str, key: &str, message: String| {
            out.push(Problem {
                entry: format!("{table}.{key}"),
                line: self.key_line(table, key),
                message,
            });
        };
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());

        // Real-time loop.
        let rt = &self.rt;
        if !positive(rt.stop_deceleration) {
            // limits::braking_step moves the velocity toward zero by this much per second: a
            // negative value would make the controlled stop speed the joints up.
            bad(
                "rt",
                "stop_deceleration",
                format!(
                    "must be a positive, finite deceleration in rad/s^2, not {}",
                    rt.stop_deceleration
                ),
            );
        }
        for (key, v) in [
            ("max_consecutive_overruns", rt.max_consecutive_overruns),
            ("feedback_timeout_cycles", rt.feedback_timeout_cycles),
        ] {
            if v == 0 {
                bad("rt", key, "must be at least 1 cycle, not 0".into());
            }
        }
        if !(0..=99).contains(&rt.priority) {
            bad(
                "rt",
                "priority",
                format!("must be a SCHED_FIFO priority 0..=99, not {}", rt.priority),
            );
        }
        if !finite(&rt.neck_target_in_plate) {
            bad(
                "rt",
                "neck_target_in_plate",
                format!("must be finite, not {:?}", rt.neck_target_in_plate),
            );
        }

        // CLIK gains: the three tracking gains pull the pin onto its reference, e^(k+1) =
        // (1 - gain * period) e^(k); at or above 1 / period the discrete loop overshoots or
        // diverges, at 0 or below it drifts or runs away.
        let g = &self.gains;
        let period = self.period();
        for (key, v) in [
            ("clik_position_gain", g.clik_position_gain),
            ("clik_orientation_gain", g.clik_orientation_gain),
            ("relative_gain", g.relative_gain),
        ] {
            if !positive(v) {
                bad(
                    "gains",
                    key,
                    format!("must be a positive, finite gain in 1/s, not {v}"),
                );
            } else if period > 0.0 && v * period >= 1.0 {
                bad(
                    "gains",
                    key,
                    format!(
                        "{v} 1/s is at or above 1 / period ({} 1/s): the discrete loop would \
                         overshoot or diverge",
                        1.0 / period
                    ),
                );
            }
        }
        for (key, v) in [
            ("damping_max", g.damping_max),
            ("joint_limit_gain", g.joint_limit_gain),
            ("posture_gain", g.posture_gain),
        ] {
            if !non_negative(v) {
                bad("gains", key, format!("must be finite and >= 0, not {v}"));
            }
        }
        if !positive(g.singular_threshold) {
            bad(
                "gains",
                "singular_threshold",
                format!("must be positive and finite, not {}", g.singular_threshold),
            );
        }
        if !finite(&g.posture) {
            bad("gains", "posture", "must be finite".into());
        }

        // Rolling-pin path (planner::pinpath, Ruckig limits).
        let p = &self.pin_path;
        for (key, v) in [
            ("ready_position_in_plate", p.ready_position_in_plate),
            ("final_position_in_plate", p.final_position_in_plate),
        ] {
            if !finite(&v) {
                bad("pin_path", key, format!("must be finite, not {v:?}"));
            }
        }
        for (key, v) in [("clearance", p.clearance), ("pass_margin", p.pass_margin)] {
            if !non_negative(v) {
                bad(
                    "pin_path",
                    key,
                    format!("must be a finite length >= 0 m, not {v}"),
                );
            }
        }
        if !positive(p.primitive_speed) {
            bad(
                "pin_path",
                "primitive_speed",
                format!(
                    "must be a positive, finite speed, not {}",
                    p.primitive_speed
                ),
            );
        }
        for (key, v) in [
            ("max_velocity", p.max_velocity),
            ("max_acceleration", p.max_acceleration),
            ("max_jerk", p.max_jerk),
        ] {
            if !v.iter().all(|&x| positive(x)) {
                bad(
                    "pin_path",
                    key,
                    format!("must be positive and finite [linear, angular], not {v:?}"),
                );
            }
        }

        // Where the plate is.
        for (key, v) in [
            ("xyz", self.plate_in_base.xyz),
            ("rpy", self.plate_in_base.rpy),
        ] {
            if !finite(&v) {
                bad("plate_in_base", key, format!("must be finite, not {v:?}"));
            }
        }

        // Plate (perception, the renderer, the planner's bounds).
        for (table, key, message) in self.plate.problems() {
            bad(table, key, message);
        }

        // Camera (renderer and perception).
        let c = &self.camera;
        for (key, v) in [("width", c.width), ("height", c.height)] {
            if v == 0 {
                bad("camera", key, "must be at least 1 pixel, not 0".into());
            }
        }
        let [fx, fy, cx, cy] = c.intrinsics;
        if !(positive(fx) && positive(fy) && cx.is_finite() && cy.is_finite()) {
            bad(
                "camera",
                "intrinsics",
                format!(
                    "needs fx, fy positive and cx, cy finite (pixels), not {:?}",
                    c.intrinsics
                ),
            );
        }
        if !(finite(&c.position_in_plate) && finite(&c.look_at_in_plate))
            || c.position_in_plate == c.look_at_in_plate
        {
            bad(
                "camera",
                "look_at_in_plate",
                format!(
                    "position_in_plate {:?} and look_at_in_plate {:?} must be finite and apart",
                    c.position_in_plate, c.look_at_in_plate
                ),
            );
        }
        if !non_negative(c.depth_noise) {
            bad(
                "camera",
                "depth_noise",
                format!("must be finite and >= 0 m, not {}", c.depth_noise),
            );
        }
        if !positive(c.fps) {
            bad(
                "camera",
                "fps",
                format!("must be positive and finite, not {}", c.fps),
            );
        }

        // Default dough.
        let d = &self.dough;
        for (key, v) in [
            ("volume", d.volume),
            ("density", d.density),
            ("min_pin_height", d.min_pin_height),
        ] {
            if !positive(v) {
                bad(
                    "dough",
                    key,
                    format!("must be positive and finite, not {v}"),
                );
            }
        }
        if !(3..=crate::dough::MAX_RADII).contains(&d.n_radii) {
            bad(
                "dough",
                "n_radii",
                format!(
                    "must be 3..={} (a state's ray count), not {}",
                    crate::dough::MAX_RADII,
                    d.n_radii
                ),
            );
        }
        out
    }

    /// Checks the map against `robot`: every actuated (non-mimic) URDF joint mapped to exactly one
    /// drive, drives only on actuated joints, known buses, node ids 1..=127 unique per bus, drive
    /// limits inside the URDF's, sane conversion factors, a `[pdo]` table equal to the codec's
    /// frames, worst-case bus load at most [`MAX_BUS_LOAD`], and the ranges of the plain numbers
    /// (rt, gains, pin_path, plate_in_base, rolling_pin, plate, camera, dough). The error names the
    /// first offending entry and its line, and counts the rest.
    pub fn validate(&self, robot: &urdf_rs::Robot) -> Result<(), ConfigError> {
        let problems = self.problems(robot);
        match problems.first() {
            None => Ok(()),
            Some(p) => Err(ConfigError::Invalid {
                origin: if self.source.origin.is_empty() {
                    "<map>".into()
                } else {
                    self.source.origin.clone()
                },
                line: p.line,
                entry: p.entry.clone(),
                message: p.message.clone(),
                others: problems.len() - 1,
            }),
        }
    }

    /// Plate frame D in base_link (shorthand for `plate_in_base.isometry()`).
    pub fn plate_in_base(&self) -> Isometry3<f64> {
        self.plate_in_base.isometry()
    }

    /// A point given in D, in base_link.
    pub fn plate_point_in_base(&self, p: [f64; 3]) -> Vector3<f64> {
        (self.plate_in_base() * nalgebra::Point3::from(p)).coords
    }
}
