//! The transition look-up table of chapter 9.5.4 (DESIGN.md section 7) and its file format.
//!
//! The SPH generator (`rodyman lutgen`) simulates actions on dough states offline and writes the
//! results here; the planner reads the file once at start and interpolates in it (eq. 9.13/9.14).
//! States are chi in the local frame of eq. 9.10 (centre 0, theta 0: radii and thickness only);
//! a transition records, for one state and one action of the grid, the resulting state in C_Y
//! relative to that local frame (radii, centre offset, theta, thickness).
//!
//! File layout (little-endian, version [`FORMAT_VERSION`]):
//!
//! ```text
//! magic    8 bytes  b"RDYMLUT\0"
//! version  u32
//! n_radii  u32
//! n_heights u32, heights_m  [f64; n_heights]
//! n_angles  u32, angles_deg [f64; n_angles]
//! params_len u32, params    [u8; params_len]   UTF-8 simulator parameters (TOML or JSON text)
//! n_states u32, states      [[f64; n_radii + 1]; n_states]          radii..., thickness
//! n_trans  u32, transitions [u32 state, u32 action, [f64; n_radii + 4]] radii..., cx, cy, theta, h
//! crc32    u32      CRC-32 (IEEE) of every byte before it
//! ```
//!
//! The action index is `height_index * n_angles + angle_index`. An angle is the direction of
//! travel of the pin relative to the state's longest ray (the local action angle phi - theta).

use std::path::Path;

use hw_config::dough::DoughShape;

/// First bytes of every LUT file.
pub const MAGIC: [u8; 8] = *b"RDYMLUT\0";
/// Version of the layout written by this code; files of another version are refused.
pub const FORMAT_VERSION: u32 = 1;

/// Why a LUT could not be read, checked or merged.
#[derive(Debug, thiserror::Error)]
pub enum LutError {
    /// The file could not be opened, read or written.
    #[error("LUT file {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The file ends before the layout says it should.
    #[error(
        "LUT file is truncated: {what} needs {needed} bytes at offset {offset}, file has {len}"
    )]
    Truncated {
        /// Field being read.
        what: &'static str,
        /// Bytes needed.
        needed: usize,
        /// Offset of the field.
        offset: usize,
        /// File length.
        len: usize,
    },
    /// Not a LUT file.
    #[error("not a RoDyMan LUT file (magic {found:02x?})")]
    BadMagic {
        /// First bytes found.
        found: Vec<u8>,
    },
    /// A LUT file of another format version.
    #[error("LUT format version {found} is not supported (this build reads version {supported})")]
    UnsupportedVersion {
        /// Version in the file.
        found: u32,
        /// Version this code reads.
        supported: u32,
    },
    /// The stored checksum does not match the content: the file is corrupted.
    #[error("LUT file is corrupted: checksum {stored:08x} stored, {computed:08x} computed")]
    Checksum {
        /// CRC in the file.
        stored: u32,
        /// CRC of the content.
        computed: u32,
    },
    /// The file's grid differs from the one expected (another action grid or radius count).
    #[error("LUT grid mismatch: {what} is {found}, expected {expected}")]
    GridMismatch {
        /// Which part of the grid.
        what: &'static str,
        /// What the file has.
        found: String,
        /// What was expected.
        expected: String,
    },
    /// Parts to merge were generated with different simulator parameters.
    #[error("LUT parts disagree on the simulator parameters (part {part})")]
    ParamsMismatch {
        /// Index of the first part that differs from part 0.
        part: usize,
    },
    /// Content that is well-formed bytes but not a valid table.
    #[error("LUT content is invalid: {0}")]
    Invalid(String),
    /// Any of the errors above in the file at `path` ([`Lut::read`]): the message names the
    /// file, and [`LutError::root`] gives the error itself to match on.
    #[error("LUT file {path}: {error}")]
    InFile {
        /// File.
        path: String,
        /// What was wrong with it.
        error: Box<LutError>,
    },
}

impl LutError {
    /// The error without the file it was found in: what to match on whether the table came
    /// from [`Lut::read`] or [`Lut::from_bytes`].
    pub fn root(&self) -> &LutError {
        match self {
            LutError::InFile { error, .. } => error.root(),
            other => other,
        }
    }
}

/// The action grid of eq. 9.8 as the LUT samples it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActionGrid {
    /// Pin heights delta above the plate, metres, ascending.
    pub heights_m: Vec<f64>,
    /// Directions of travel relative to the longest ray, degrees in [0, 360), ascending.
    pub angles_deg: Vec<f64>,
}

impl Default for ActionGrid {
    /// The chapter's grid (section 9.8.2): 7 heights 8..20 mm every 2 mm; 8 directions every 45
    /// degrees, i.e. 4 axes x forward/backward.
    fn default() -> Self {
        ActionGrid {
            heights_m: (0..7).map(|i| 0.008 + 0.002 * i as f64).collect(),
            angles_deg: (0..8).map(|i| 45.0 * i as f64).collect(),
        }
    }
}

impl ActionGrid {
    /// Number of actions.
    pub fn len(&self) -> usize {
        self.heights_m.len() * self.angles_deg.len()
    }

    /// Whether the grid has no action.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Action index of (height index, angle index).
    pub fn index(&self, height: usize, angle: usize) -> usize {
        height * self.angles_deg.len() + angle
    }

    /// (height m, angle deg) of action `index`.
    pub fn action(&self, index: usize) -> (f64, f64) {
        let na = self.angles_deg.len();
        (self.heights_m[index / na], self.angles_deg[index % na])
    }

    /// Checks that the grid is usable: non-empty, finite, strictly ascending, positive heights,
    /// angles in [0, 360).
    pub fn validate(&self) -> Result<(), LutError> {
        if self.heights_m.is_empty() || self.angles_deg.is_empty() {
            return Err(LutError::Invalid("the action grid is empty".into()));
        }
        let ascending =
            |v: &[f64]| v.windows(2).all(|w| w[0] < w[1]) && v.iter().all(|x| x.is_finite());
        if !ascending(&self.heights_m) || self.heights_m[0] <= 0.0 {
            return Err(LutError::Invalid(format!(
                "heights must be positive and strictly ascending: {:?}",
                self.heights_m
            )));
        }
        if !ascending(&self.angles_deg)
            || self.angles_deg[0] < 0.0
            || *self.angles_deg.last().unwrap_or(&0.0) >= 360.0
        {
            return Err(LutError::Invalid(format!(
                "angles must be strictly ascending in [0, 360): {:?}",
                self.angles_deg
            )));
        }
        Ok(())
    }
}

/// What identifies a table: radius count, action grid and the simulator that filled it.
#[derive(Debug, Clone, PartialEq)]
pub struct LutHeader {
    /// Radii per state N.
    pub n_radii: usize,
    /// The action grid.
    pub grid: ActionGrid,
    /// Simulator parameters as text (the scenario TOML/JSON), kept for provenance and merges.
    pub sim_params: String,
}

/// One simulated transition.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// Index of the start state in [`Lut::states`].
    pub state: usize,
    /// Action index in the grid ([`ActionGrid::index`]).
    pub action: usize,
    /// Resulting state in C_Y relative to the start state's local frame.
    pub result: DoughShape,
}

/// A transition table.
#[derive(Debug, Clone, PartialEq)]
pub struct Lut {
    /// Radius count, grid and provenance.
    pub header: LutHeader,
    /// Start states chi (centre 0, theta 0).
    pub states: Vec<DoughShape>,
    /// Transitions, in insertion order.
    pub transitions: Vec<Transition>,
}

/// Builds a table state by state and transition by transition, checking each entry.
#[derive(Debug, Clone)]
pub struct LutBuilder {
    lut: Lut,
}

impl LutBuilder {
    /// An empty table with this header.
    pub fn new(header: LutHeader) -> Result<Self, LutError> {
        header.grid.validate()?;
        if !(3..=hw_config::dough::MAX_RADII).contains(&header.n_radii) {
            return Err(LutError::Invalid(format!(
                "n_radii {} out of 3..={}",
                header.n_radii,
                hw_config::dough::MAX_RADII
            )));
        }
        Ok(LutBuilder {
            lut: Lut {
                header,
                states: Vec::new(),
                transitions: Vec::new(),
            },
        })
    }

    /// Adds a start state (its centre and theta are dropped: the table is in the local frame);
    /// returns its index.
    pub fn add_state(&mut self, chi: &DoughShape) -> Result<usize, LutError> {
        let index = self.lut.states.len();
        check_shape(chi, self.lut.header.n_radii, &format!("state {index}"))?;
        self.lut.states.push(chi.local());
        Ok(self.lut.states.len() - 1)
    }

    /// Adds the result of `action` on state `state`.
    pub fn add_transition(
        &mut self,
        state: usize,
        action: usize,
        result: &DoughShape,
    ) -> Result<(), LutError> {
        // Named by its index and entry, so a bad one can be found in the file or the generator.
        let which = format!(
            "transition {} (state {state}, action {action})",
            self.lut.transitions.len()
        );
        if state >= self.lut.states.len() {
            return Err(LutError::Invalid(format!(
                "{which}: from state {state}, table has {} states",
                self.lut.states.len()
            )));
        }
        if action >= self.lut.header.grid.len() {
            return Err(LutError::Invalid(format!(
                "{which}: action {action}, grid has {} actions",
                self.lut.header.grid.len()
            )));
        }
        check_shape(result, self.lut.header.n_radii, &format!("{which} result"))?;
        self.lut.transitions.push(Transition {
            state,
            action,
            result: result.clone(),
        });
        Ok(())
    }

    /// The finished table.
    pub fn build(self) -> Lut {
        self.lut
    }
}

fn check_shape(s: &DoughShape, n: usize, what: &str) -> Result<(), LutError> {
    if s.radii.len() != n {
        return Err(LutError::GridMismatch {
            what: "radii per state",
            found: format!("{} ({what})", s.radii.len()),
            expected: n.to_string(),
        });
    }
    s.validate()
        .map_err(|e| LutError::Invalid(format!("{what}: {e}")))
}

impl Lut {
    /// Serialises the table (layout in the module docs).
    pub fn to_bytes(&self) -> Vec<u8> {
        let h = &self.header;
        let mut b = Vec::with_capacity(
            64 + h.sim_params.len()
                + self.states.len() * (h.n_radii + 1) * 8
                + self.transitions.len() * (8 + (h.n_radii + 4) * 8),
        );
        b.extend_from_slice(&MAGIC);
        put_u32(&mut b, FORMAT_VERSION);
        put_u32(&mut b, h.n_radii as u32);
        put_u32(&mut b, h.grid.heights_m.len() as u32);
        h.grid.heights_m.iter().for_each(|&x| put_f64(&mut b, x));
        put_u32(&mut b, h.grid.angles_deg.len() as u32);
        h.grid.angles_deg.iter().for_each(|&x| put_f64(&mut b, x));
        put_u32(&mut b, h.sim_params.len() as u32);
        b.extend_from_slice(h.sim_params.as_bytes());
        put_u32(&mut b, self.states.len() as u32);
        for s in &self.states {
            s.radii.iter().for_each(|&r| put_f64(&mut b, r));
            put_f64(&mut b, s.thickness);
        }
        put_u32(&mut b, self.transitions.len() as u32);
        for t in &self.transitions {
            put_u32(&mut b, t.state as u32);
            put_u32(&mut b, t.action as u32);
            let r = &t.result;
            r.radii.iter().for_each(|&x| put_f64(&mut b, x));
            put_f64(&mut b, r.center[0]);
            put_f64(&mut b, r.center[1]);
            put_f64(&mut b, r.theta);
            put_f64(&mut b, r.thickness);
        }
        let crc = crc32fast::hash(&b);
        put_u32(&mut b, crc);
        b
    }

    /// Parses a table from bytes, refusing truncated, corrupted and foreign content.
    pub fn from_bytes(bytes: &[u8]) -> Result<Lut, LutError> {
        let mut r = Reader { b: bytes, at: 0 };
        let magic = r.take(8, "magic")?;
        if magic != MAGIC {
            return Err(LutError::BadMagic {
                found: magic.to_vec(),
            });
        }
        let version = r.u32("format version")?;
        if version != FORMAT_VERSION {
            return Err(LutError::UnsupportedVersion {
                found: version,
                supported: FORMAT_VERSION,
            });
        }
        // The checksum covers everything; check it before trusting any count in the body, so a
        // flipped bit is reported as corruption rather than as a strange table.
        if bytes.len() < r.at + 4 {
            return Err(LutError::Truncated {
                what: "checksum",
                needed: 4,
                offset: r.at,
                len: bytes.len(),
            });
        }
        let body = &bytes[..bytes.len() - 4];
        let stored = u32::from_le_bytes(bytes[bytes.len() - 4..].try_into().unwrap_or([0; 4]));
        let computed = crc32fast::hash(body);
        // A short file also fails the checksum; parse first (on the body) so truncation is named
        // as such, then report a checksum mismatch for content that parses.
        let parsed = parse_body(&mut Reader { b: body, at: r.at });
        match parsed {
            Err(e @ LutError::Truncated { .. }) if stored != computed => Err(e),
            _ if stored != computed => Err(LutError::Checksum { stored, computed }),
            other => other,
        }
    }

    /// Writes the table to `path`.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), LutError> {
        let p = path.as_ref();
        std::fs::write(p, self.to_bytes()).map_err(|source| LutError::Io {
            path: p.display().to_string(),
            source,
        })
    }

    /// Reads and checks the table at `path`. Every error names the file: an I/O error as
    /// [`LutError::Io`], anything wrong with the content as [`LutError::InFile`].
    pub fn read(path: impl AsRef<Path>) -> Result<Lut, LutError> {
        let p = path.as_ref();
        let bytes = std::fs::read(p).map_err(|source| LutError::Io {
            path: p.display().to_string(),
            source,
        })?;
        Lut::from_bytes(&bytes).map_err(|e| LutError::InFile {
            path: p.display().to_string(),
            error: Box::new(e),
        })
    }

    /// Refuses a table whose radius count or action grid differs from what the caller expects.
    pub fn expect_grid(&self, n_radii: usize, grid: &ActionGrid) -> Result<(), LutError> {
        if self.header.n_radii != n_radii {
            return Err(LutError::GridMismatch {
                what: "radii per state",
                found: self.header.n_radii.to_string(),
                expected: n_radii.to_string(),
            });
        }
        let same = |a: &[f64], b: &[f64]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
        };
        if !same(&self.header.grid.heights_m, &grid.heights_m) {
            return Err(LutError::GridMismatch {
                what: "heights (m)",
                found: format!("{:?}", self.header.grid.heights_m),
                expected: format!("{:?}", grid.heights_m),
            });
        }
        if !same(&self.header.grid.angles_deg, &grid.angles_deg) {
            return Err(LutError::GridMismatch {
                what: "angles (deg)",
                found: format!("{:?}", self.header.grid.angles_deg),
                expected: format!("{:?}", grid.angles_deg),
            });
        }
        Ok(())
    }

    /// Joins shards generated with the same grid and simulator parameters. States that occur in
    /// several parts (bit-identical) become one; a (state, action) pair simulated twice keeps the
    /// first part's result.
    pub fn merge(parts: &[Lut]) -> Result<Lut, LutError> {
        let first = parts
            .first()
            .ok_or_else(|| LutError::Invalid("nothing to merge".into()))?;
        let mut b = LutBuilder::new(first.header.clone())?;
        let mut index: std::collections::HashMap<Vec<u64>, usize> = Default::default();
        let mut seen: std::collections::HashSet<(usize, usize)> = Default::default();
        let key = |s: &DoughShape| -> Vec<u64> {
            s.radii
                .iter()
                .chain(std::iter::once(&s.thickness))
                .map(|x| x.to_bits())
                .collect()
        };
        for (pi, part) in parts.iter().enumerate() {
            part.expect_grid(first.header.n_radii, &first.header.grid)?;
            if part.header.sim_params != first.header.sim_params {
                return Err(LutError::ParamsMismatch { part: pi });
            }
            let mut remap = Vec::with_capacity(part.states.len());
            for s in &part.states {
                let k = key(s);
                let i = match index.get(&k) {
                    Some(&i) => i,
                    None => {
                        let i = b.add_state(s)?;
                        index.insert(k, i);
                        i
                    }
                };
                remap.push(i);
            }
            for t in &part.transitions {
                let s = remap[t.state];
                if seen.insert((s, t.action)) {
                    b.add_transition(s, t.action, &t.result)?;
                }
            }
        }
        Ok(b.build())
    }

    /// Transitions grouped by start state: `by_state()[s]` lists (action, result).
    pub fn by_state(&self) -> Vec<Vec<(usize, &DoughShape)>> {
        let mut v = vec![Vec::new(); self.states.len()];
        for t in &self.transitions {
            v[t.state].push((t.action, &t.result));
        }
        v
    }
}

fn parse_body(r: &mut Reader<'_>) -> Result<Lut, LutError> {
    let n_radii = r.u32("n_radii")? as usize;
    if !(3..=hw_config::dough::MAX_RADII).contains(&n_radii) {
        return Err(LutError::Invalid(format!("n_radii {n_radii}")));
    }
    let nh = r.u32("n_heights")? as usize;
    let heights_m = r.f64s(nh, "heights")?;
    let na = r.u32("n_angles")? as usize;
    let angles_deg = r.f64s(na, "angles")?;
    let np = r.u32("params length")? as usize;
    let params = r.take(np, "simulator parameters")?;
    let sim_params = String::from_utf8(params.to_vec())
        .map_err(|_| LutError::Invalid("simulator parameters are not UTF-8".into()))?;
    let mut b = LutBuilder::new(LutHeader {
        n_radii,
        grid: ActionGrid {
            heights_m,
            angles_deg,
        },
        sim_params,
    })?;
    let ns = r.u32("n_states")? as usize;
    r.need(ns.saturating_mul((n_radii + 1) * 8), "states")?;
    for _ in 0..ns {
        let radii = r.f64s(n_radii, "state radii")?;
        let thickness = r.f64("state thickness")?;
        b.add_state(&DoughShape {
            center: [0.0, 0.0],
            theta: 0.0,
            radii,
            thickness,
        })?;
    }
    let nt = r.u32("n_transitions")? as usize;
    r.need(nt.saturating_mul(8 + (n_radii + 4) * 8), "transitions")?;
    for _ in 0..nt {
        let state = r.u32("transition state")? as usize;
        let action = r.u32("transition action")? as usize;
        let radii = r.f64s(n_radii, "transition radii")?;
        let cx = r.f64("transition cx")?;
        let cy = r.f64("transition cy")?;
        let theta = r.f64("transition theta")?;
        let thickness = r.f64("transition thickness")?;
        b.add_transition(
            state,
            action,
            &DoughShape {
                center: [cx, cy],
                theta,
                radii,
                thickness,
            },
        )?;
    }
    if r.at != r.b.len() {
        return Err(LutError::Invalid(format!(
            "{} unexpected bytes after the transitions",
            r.b.len() - r.at
        )));
    }
    Ok(b.build())
}

fn put_u32(b: &mut Vec<u8>, x: u32) {
    b.extend_from_slice(&x.to_le_bytes());
}

fn put_f64(b: &mut Vec<u8>, x: f64) {
    b.extend_from_slice(&x.to_le_bytes());
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn need(&self, n: usize, what: &'static str) -> Result<(), LutError> {
        if self.b.len().saturating_sub(self.at) < n {
            return Err(LutError::Truncated {
                what,
                needed: n,
                offset: self.at,
                len: self.b.len(),
            });
        }
        Ok(())
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], LutError> {
        self.need(n, what)?;
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    fn u32(&mut self, what: &'static str) -> Result<u32, LutError> {
        let s = self.take(4, what)?;
        Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }

    fn f64(&mut self, what: &'static str) -> Result<f64, LutError> {
        let s = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(f64::from_le_bytes(a))
    }

    fn f64s(&mut self, n: usize, what: &'static str) -> Result<Vec<f64>, LutError> {
        self.need(n.saturating_mul(8), what)?;
        (0..n).map(|_| self.f64(what)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Lut {
        let mut b = LutBuilder::new(LutHeader {
            n_radii: 8,
            grid: ActionGrid::default(),
            sim_params: "[sph]\nparticle_radius = 0.00125\n".into(),
        })
        .unwrap();
        let s = b
            .add_state(&DoughShape::disk([0.0, 0.0], 0.04, 8, 0.08))
            .unwrap();
        let e = b
            .add_state(&DoughShape::ellipse([0.0, 0.0], 0.06, 0.04, 0.0, 8, 0.03))
            .unwrap();
        for (st, a) in [(s, 0), (s, 13), (e, 55)] {
            let r = DoughShape::ellipse([0.004, -0.001], 0.07, 0.05, 0.3, 8, 0.02);
            b.add_transition(st, a, &r).unwrap();
        }
        b.build()
    }

    #[test]
    fn a_table_written_and_read_back_is_identical() {
        let lut = small();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.lut");
        lut.write(&p).unwrap();
        assert_eq!(Lut::read(&p).unwrap(), lut);
    }

    #[test]
    fn a_truncated_file_is_refused_as_truncated() {
        let bytes = small().to_bytes();
        for cut in [3, 10, 40, bytes.len() / 2, bytes.len() - 1] {
            let e = Lut::from_bytes(&bytes[..cut]).unwrap_err();
            assert!(matches!(e, LutError::Truncated { .. }), "cut {cut}: {e}");
        }
    }

    #[test]
    fn a_flipped_byte_is_refused_as_corrupted() {
        let mut bytes = small().to_bytes();
        let i = bytes.len() - 30;
        bytes[i] ^= 0x40;
        let e = Lut::from_bytes(&bytes).unwrap_err();
        assert!(matches!(e, LutError::Checksum { .. }), "{e}");
    }

    #[test]
    fn a_foreign_file_is_refused_by_its_magic() {
        let mut bytes = small().to_bytes();
        bytes[0] = b'X';
        assert!(matches!(
            Lut::from_bytes(&bytes).unwrap_err(),
            LutError::BadMagic { .. }
        ));
    }

    #[test]
    fn another_format_version_is_refused_with_both_versions_named() {
        let mut bytes = small().to_bytes();
        bytes[8..12].copy_from_slice(&7u32.to_le_bytes());
        let e = Lut::from_bytes(&bytes).unwrap_err();
        assert!(
            matches!(
                e,
                LutError::UnsupportedVersion {
                    found: 7,
                    supported: FORMAT_VERSION
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn a_table_of_another_grid_is_refused_with_the_differing_part_named() {
        let lut = small();
        let mut g = ActionGrid::default();
        g.heights_m.pop();
        let e = lut.expect_grid(8, &g).unwrap_err();
        assert!(
            matches!(
                e,
                LutError::GridMismatch {
                    what: "heights (m)",
                    ..
                }
            ),
            "{e}"
        );
        let e = lut.expect_grid(36, &ActionGrid::default()).unwrap_err();
        assert!(
            matches!(
                e,
                LutError::GridMismatch {
                    what: "radii per state",
                    ..
                }
            ),
            "{e}"
        );
        assert!(lut.expect_grid(8, &ActionGrid::default()).is_ok());
    }

    #[test]
    fn merging_shards_unites_shared_states_and_keeps_every_transition() {
        let lut = small();
        let mut a = lut.clone();
        a.transitions.truncate(1);
        let mut b = lut.clone();
        b.transitions.drain(..1);
        let m = Lut::merge(&[a, b]).unwrap();
        assert_eq!(m.states.len(), 2);
        assert_eq!(m.transitions, lut.transitions);
    }

    #[test]
    fn merging_parts_of_different_simulators_or_grids_is_refused() {
        let a = small();
        let mut b = small();
        b.header.sim_params.push_str("viscosity = 1\n");
        assert!(matches!(
            Lut::merge(&[a.clone(), b]).unwrap_err(),
            LutError::ParamsMismatch { part: 1 }
        ));
        let mut c = small();
        c.header.grid.angles_deg = vec![0.0, 90.0, 180.0, 270.0];
        c.transitions.clear();
        assert!(matches!(
            Lut::merge(&[a, c]).unwrap_err(),
            LutError::GridMismatch { .. }
        ));
    }

    /// `bytes` with its checksum recomputed: content that is wrong but not corrupted.
    fn resealed(mut bytes: Vec<u8>) -> Vec<u8> {
        let n = bytes.len() - 4;
        let crc = crc32fast::hash(&bytes[..n]);
        bytes[n..].copy_from_slice(&crc.to_le_bytes());
        bytes
    }

    #[test]
    fn every_error_reading_a_file_names_the_file_and_keeps_its_kind() {
        let dir = tempfile::tempdir().unwrap();
        let good = small().to_bytes();
        // Layout of small(): 8 radii, the default grid (7 heights, 8 angles), the parameters.
        let states_at = 8 + 4 + 4 + 4 + 7 * 8 + 4 + 8 * 8 + 4 + small().header.sim_params.len();
        let mut flipped = good.clone();
        let i = flipped.len() - 30;
        flipped[i] ^= 0x40;
        let mut magic = good.clone();
        magic[0] = b'X';
        let mut version = good.clone();
        version[8..12].copy_from_slice(&7u32.to_le_bytes());
        // State 1's first radius NaN, checksum intact: parses, and is refused as content.
        let mut nan_state = good.clone();
        let at = states_at + 4 + 9 * 8;
        nan_state[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
        let nan_state = resealed(nan_state);
        // (file name, bytes, the kind of error, what its message says)
        type Case = (&'static str, Vec<u8>, fn(&LutError) -> bool, &'static str);
        let cases: [Case; 5] = [
            (
                "truncated.lut",
                good[..good.len() / 2].to_vec(),
                |e| matches!(e, LutError::Truncated { .. }),
                "truncated",
            ),
            (
                "flipped.lut",
                flipped,
                |e| matches!(e, LutError::Checksum { .. }),
                "corrupted",
            ),
            (
                "magic.lut",
                magic,
                |e| matches!(e, LutError::BadMagic { .. }),
                "not a RoDyMan LUT",
            ),
            (
                "version.lut",
                version,
                |e| {
                    matches!(
                        e,
                        LutError::UnsupportedVersion {
                            found: 7,
                            supported: FORMAT_VERSION
                        }
                    )
                },
                "version 7",
            ),
            (
                "nan_state.lut",
                nan_state,
                |e| matches!(e, LutError::Invalid(_)),
                "state 1: ",
            ),
        ];
        for (name, bytes, kind, says) in cases {
            let p = dir.path().join(name);
            std::fs::write(&p, &bytes).unwrap();
            let e = Lut::read(&p).unwrap_err();
            let text = e.to_string();
            assert!(
                text.starts_with(&format!("LUT file {}: ", p.display())),
                "{text}"
            );
            assert!(text.contains(says), "{name}: {text}");
            assert!(kind(e.root()), "{name}: {text}");
            // The same bytes from memory: the bare error, no file to name.
            let bare = Lut::from_bytes(&bytes).unwrap_err();
            assert!(kind(&bare) && bare.root().to_string() == bare.to_string());
        }
        let e = Lut::read(dir.path().join("missing.lut")).unwrap_err();
        assert!(e.to_string().contains("missing.lut"), "{e}");
        assert!(matches!(e.root(), LutError::Io { .. }));
    }

    #[test]
    fn a_bad_entry_is_refused_with_its_state_or_transition_index() {
        let mut b = LutBuilder::new(small().header).unwrap();
        let s0 = b
            .add_state(&DoughShape::disk([0.0, 0.0], 0.04, 8, 0.08))
            .unwrap();
        let mut bad = DoughShape::disk([0.0, 0.0], 0.04, 8, 0.08);
        bad.thickness = f64::INFINITY;
        let e = b.add_state(&bad).unwrap_err().to_string();
        assert!(e.contains("state 1: "), "{e}");
        let e = b
            .add_state(&DoughShape::disk([0.0, 0.0], 0.04, 36, 0.08))
            .unwrap_err()
            .to_string();
        assert!(e.contains("(state 1)"), "{e}");
        let r = DoughShape::disk([0.0, 0.0], 0.05, 8, 0.05);
        b.add_transition(s0, 0, &r).unwrap();
        let mut nan = r.clone();
        nan.radii[2] = f64::NAN;
        let e = b.add_transition(s0, 13, &nan).unwrap_err().to_string();
        assert!(
            e.contains("transition 1 (state 0, action 13) result: "),
            "{e}"
        );
        let e = b.add_transition(s0, 56, &r).unwrap_err().to_string();
        assert!(e.contains("transition 1 (state 0, action 56): "), "{e}");
        let e = b.add_transition(4, 0, &r).unwrap_err().to_string();
        assert!(e.contains("transition 1 (state 4, action 0): "), "{e}");
    }

    #[test]
    fn entries_with_the_wrong_radius_count_or_action_are_refused() {
        let mut b = LutBuilder::new(small().header).unwrap();
        assert!(matches!(
            b.add_state(&DoughShape::disk([0.0, 0.0], 0.04, 36, 0.08)),
            Err(LutError::GridMismatch { .. })
        ));
        let s = b
            .add_state(&DoughShape::disk([0.0, 0.0], 0.04, 8, 0.08))
            .unwrap();
        let r = DoughShape::disk([0.0, 0.0], 0.05, 8, 0.05);
        assert!(b.add_transition(s, 56, &r).is_err());
        assert!(b.add_transition(s + 1, 0, &r).is_err());
    }
}
