//! LUT generation (chapter 9.5.4 and 9.8.2): which states, which transitions, in which shard,
//! and the checkpoint that lets an interrupted run resume. The file format of the table lives in
//! `planner::lut`; `rodyman lutgen` turns a [`ShardOutput`] into that file.
//!
//! States. The table starts from the default ball. New states are found breadth-first, as the
//! chapter's Fig. 9.16 sequence does: the scenario's expansion actions (low passes along and
//! across the longest ray first) are applied in order to each known state, and a result whose
//! eq. 9.11 similarity to every known state, minimised over the ray shift
//! ([`crate::scenario::shape_distance`]), exceeds `lut.min_similarity` becomes a new state in
//! the local frame (centre 0, theta 0), until `lut.states` are known. This discovery is sequential
//! and deterministic; every shard repeats it (about `states` transitions, cached in the
//! checkpoint), so shards never need to talk to each other.
//!
//! Shards. Transition `k = state * n_actions + action` belongs to shard `k mod N` (round robin
//! spreads cheap and expensive states evenly). A shard's output holds every state and its own
//! transitions; `planner::lut::Lut::merge` joins the shards.
//!
//! Checkpoint. Every finished transition is appended as one JSON line (floats as their IEEE bits,
//! so a resumed run is bit-identical to an uninterrupted one) to the checkpoint file, after a
//! header line naming the scenario, the number of states and the shard split; a run finds the
//! transitions already there and skips them. A torn last line (the process killed mid-write) is
//! dropped; a checkpoint of another scenario, state count or shard split is refused
//! ([`LutgenError::Checkpoint`] says which and how to go on): with `seeds_after_expansion` the
//! state count moves states (2 states: the ball and the seed; 3: the ball, an expanded state,
//! the seed), so a checkpoint's "state 1" may be another state than this run's.
//!
//! Extending a table. A scenario that differs from a table's only by more states and appended
//! seeds ([`check_extension`]) keeps the table's states in their places when the seeds come after
//! the expansion, so [`run_shard_extending`] takes the table's transitions instead of simulating
//! them again: adding a seed to the shipped table costs its 56 passes, not the whole table. Each
//! state is checked against the table's as discovery finds it, and a transition of the table is
//! used only for a state found equal, so nothing of the table is ever used for another state.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::Path;

use hw_config::dough::DoughShape;

use crate::scenario::{shape_distance, InitialShape, Scenario};
use crate::transition::{mean_footprint, simulate_transition, Action, TransitionError};

/// Errors of a generation run.
#[derive(Debug, thiserror::Error)]
pub enum LutgenError {
    /// Bad shard split.
    #[error("shard {shard} of {shards}: need shards >= 1 and shard < shards")]
    BadShard {
        /// Index.
        shard: usize,
        /// Count.
        shards: usize,
    },
    /// Checkpoint file error.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// File.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A transition failed.
    #[error("transition (state {state}, action {action}): {source}")]
    Transition {
        /// State index.
        state: usize,
        /// Action index.
        action: usize,
        /// Cause.
        source: TransitionError,
    },
    /// The table to extend was not made with this scenario less its added states and seeds.
    #[error("the table to extend is not this scenario's with fewer states or seeds: {message}")]
    NotAnExtension {
        /// What differs.
        message: String,
    },
    /// Discovery found another state than the extended table's at this place.
    #[error(
        "state {index} of this discovery is not the extended table's state {index}: the added \
         states or seeds move it (seeds placed before the expansion do; set \
         lut.seeds_after_expansion = true); nothing of the table was used for it"
    )]
    BaseStateMoved {
        /// Index of the first state that differs.
        index: usize,
    },
    /// The expansion found fewer states than asked.
    #[error("state discovery found only {found} distinct states of {wanted}: add expansion actions or lower lut.min_similarity")]
    TooFewStates {
        /// Found.
        found: usize,
        /// Wanted.
        wanted: usize,
    },
}

/// Which slice of the (state, action) grid a run computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardSpec {
    /// Number of shards N.
    pub shards: usize,
    /// This shard I in 0..N.
    pub shard: usize,
}

impl ShardSpec {
    /// The whole grid in one run.
    pub const ALL: ShardSpec = ShardSpec {
        shards: 1,
        shard: 0,
    };

    /// Checks the split.
    pub fn validate(&self) -> Result<(), LutgenError> {
        if self.shards == 0 || self.shard >= self.shards {
            return Err(LutgenError::BadShard {
                shard: self.shard,
                shards: self.shards,
            });
        }
        Ok(())
    }

    /// Whether transition `k` belongs to this shard.
    pub fn owns(&self, k: usize) -> bool {
        k % self.shards == self.shard
    }
}

/// One finished transition.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Start state index.
    pub state: usize,
    /// Action index (height index * n_angles + angle index).
    pub action: usize,
    /// Result in the start state's local frame.
    pub result: DoughShape,
    /// Wall-clock seconds it took (0 when read back from a checkpoint written by an older run).
    pub wall_seconds: f64,
    /// Particle-steps it took.
    pub particle_steps: u64,
}

/// A transition the simulator refused as diverged ([`TransitionError::Diverged`]): left out of
/// the table, which says so (`lutgen info`: `complete` false, `missing`), instead of ending a
/// half-hour generation on one pass. The planner's interpolation predicts that action from the
/// neighbour states that have it, and says when none has (eq. 9.13's support).
#[derive(Debug, Clone, PartialEq)]
pub struct DivergedPass {
    /// Start state index.
    pub state: usize,
    /// Action index.
    pub action: usize,
    /// The simulator's message.
    pub message: String,
}

/// A table being extended ([`run_shard_extending`]): its states and transitions (results in
/// their start state's local frame), made with a scenario [`check_extension`] accepted.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Base {
    /// The table's states chi, state 0 the ball.
    pub states: Vec<DoughShape>,
    /// Its transitions by (state, action).
    pub transitions: BTreeMap<(usize, usize), DoughShape>,
}

/// Whether a table made with scenario `old` can be extended by a run of `new` for `n_states`
/// states: the same scenario in everything but `lut.states` (not fewer than `old_states`, the
/// table's) and `lut.seeds` (the table's seeds first, in order). Names the first difference.
pub fn check_extension(
    old: &Scenario,
    old_states: usize,
    new: &Scenario,
    n_states: usize,
) -> Result<(), LutgenError> {
    let refuse = |message: String| Err(LutgenError::NotAnExtension { message });
    if n_states < old_states {
        return refuse(format!(
            "{n_states} states asked, the table has {old_states}"
        ));
    }
    let kept = old.lut.seeds.len();
    if new.lut.seeds.len() < kept || new.lut.seeds[..kept] != old.lut.seeds[..] {
        return refuse(format!(
            "the table's {kept} seeds are not the first of this scenario's {} (seeds may only \
             be appended)",
            new.lut.seeds.len()
        ));
    }
    let mut same = old.clone();
    same.lut.states = new.lut.states;
    same.lut.seeds = new.lut.seeds.clone();
    if old.lut.seeds.is_empty() {
        // Where seeds go made no difference to a table without any.
        same.lut.seeds_after_expansion = new.lut.seeds_after_expansion;
    }
    let (a, b) = (same.to_toml(), new.to_toml());
    if let Some((x, y)) = a.lines().zip(b.lines()).find(|(x, y)| x != y) {
        return refuse(format!("the table has `{x}`, this scenario `{y}`"));
    }
    if a != b {
        return refuse("the scenarios differ in length".into());
    }
    Ok(())
}

/// What a shard produced.
#[derive(Debug, Clone, PartialEq)]
pub struct ShardOutput {
    /// All states chi (local frame), state 0 the ball.
    pub states: Vec<DoughShape>,
    /// This shard's transitions, ordered by (state, action), the diverged ones left out.
    pub entries: Vec<Entry>,
    /// This shard's transitions that diverged (in the table's order), and those of the
    /// discovery's expansion passes, which found no state.
    pub diverged: Vec<DivergedPass>,
    /// Transitions simulated by this run (the rest came from the checkpoint).
    pub simulated: usize,
}

/// Progress of a run, for a progress bar.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Transitions of this shard done (simulated or from the checkpoint).
    pub done: usize,
    /// Transitions of this shard in all.
    pub total: usize,
    /// Transitions simulated by this run so far (the rest came from the checkpoint): what a
    /// rate and an ETA are made of, since a resumed run reads a checkpoint's share at once.
    pub simulated: usize,
    /// Transitions of this shard still to simulate (not done, and neither in the checkpoint nor
    /// in an extended table), so an ETA covers only them; unknown (0) while discovering.
    pub to_simulate: usize,
    /// Whether the state set is still being discovered (total not final yet).
    pub discovering: bool,
}

/// When a run whose progress goes to a log (stderr not a terminal, so no progress bar) prints a
/// line: after every [`ProgressLog::EVERY`] transitions simulated or [`ProgressLog::INTERVAL`]
/// after the last line, whichever comes first, and at the end of the shard. Every tenth of a
/// shard, as before, was hours between lines at the default resolution. Transitions read from
/// a checkpoint or an extended table do not count (a resumed run replays hundreds at once); the
/// minute does. A report comes after each transition, so a single transition longer than the
/// interval gives one line when it ends.
#[derive(Debug, Clone)]
pub struct ProgressLog {
    every: usize,
    interval: std::time::Duration,
    last_simulated: usize,
    last_at: std::time::Instant,
    discovering: Option<bool>,
}

impl ProgressLog {
    /// Transitions simulated between lines at most.
    pub const EVERY: usize = 10;
    /// Time between lines at most (as long as transitions end within it).
    pub const INTERVAL: std::time::Duration = std::time::Duration::from_secs(60);

    /// A log with the default spacing of lines, its clock started at `now`.
    pub fn new(now: std::time::Instant) -> ProgressLog {
        ProgressLog::with(Self::EVERY, Self::INTERVAL, now)
    }

    /// A log with a line every `every` transitions simulated or `interval`.
    pub fn with(
        every: usize,
        interval: std::time::Duration,
        now: std::time::Instant,
    ) -> ProgressLog {
        ProgressLog {
            every: every.max(1),
            interval,
            last_simulated: 0,
            last_at: now,
            discovering: None,
        }
    }

    /// Whether the report `p`, arriving at `now`, is to be printed (and, if so, counts as the
    /// last line printed).
    pub fn due(&mut self, p: &Progress, now: std::time::Instant) -> bool {
        let first_of_phase = self.discovering != Some(p.discovering);
        self.discovering = Some(p.discovering);
        let due = first_of_phase
            || p.simulated >= self.last_simulated + self.every
            || now.saturating_duration_since(self.last_at) >= self.interval
            || (!p.discovering && p.done == p.total);
        if due {
            self.last_simulated = p.simulated;
            self.last_at = now;
        }
        due
    }
}

/// The action of index `a` of the scenario's grid, in the local frame.
pub fn action_of(scn: &Scenario, a: usize) -> Action {
    let na = scn.lut.angles_deg.len();
    Action {
        height: scn.lut.heights_m[a / na],
        angle: scn.lut.angles_deg[a % na].to_radians(),
    }
}

/// Index of the grid action nearest to (height m, angle deg).
fn action_index(scn: &Scenario, h: f64, ang: f64) -> usize {
    let nearest = |v: &[f64], x: f64| {
        v.iter()
            .enumerate()
            .min_by(|a, b| (a.1 - x).abs().total_cmp(&(b.1 - x).abs()))
            .map(|(i, _)| i)
            .unwrap_or(0)
    };
    nearest(&scn.lut.heights_m, h) * scn.lut.angles_deg.len() + nearest(&scn.lut.angles_deg, ang)
}

fn start_shape(scn: &Scenario, states: &[DoughShape], s: usize) -> InitialShape {
    if s == 0 {
        if let InitialShape::Ball { volume } = scn.dough {
            return InitialShape::Ball { volume };
        }
        return scn.dough.clone();
    }
    InitialShape::State {
        state: states[s].clone(),
    }
}

struct Checkpoint {
    path: String,
    file: std::fs::File,
    done: BTreeMap<(usize, usize), Entry>,
    /// Passes recorded as diverged: not simulated again on resume (they would diverge again,
    /// the simulation being deterministic).
    diverged: BTreeMap<(usize, usize), String>,
}

fn bits(v: &[f64]) -> Vec<String> {
    v.iter().map(|x| format!("{:016x}", x.to_bits())).collect()
}

fn unbits(v: &serde_json::Value) -> Option<Vec<f64>> {
    v.as_array()?
        .iter()
        .map(|s| {
            u64::from_str_radix(s.as_str()?, 16)
                .ok()
                .map(f64::from_bits)
        })
        .collect()
}

/// Version of the checkpoint header: 2 adds the state count and the shard split to version 1's
/// scenario.
const CHECKPOINT_VERSION: u64 = 2;

fn header_line(scn: &Scenario, n_states: usize, spec: ShardSpec) -> String {
    serde_json::json!({
        "rodyman_lutgen_checkpoint": CHECKPOINT_VERSION,
        "scenario": scn.to_toml(),
        "states": n_states,
        "shards": spec.shards,
        "shard": spec.shard,
    })
    .to_string()
}

/// Why a checkpoint's header line is not this run's (`None`: it is), with what to do.
fn header_mismatch(text: &str, scn: &Scenario, n_states: usize, spec: ShardSpec) -> Option<String> {
    let how =
        "delete the checkpoint to start afresh, or rerun with the options it was written with";
    let Ok(v) = serde_json::from_str::<serde_json::Value>(text) else {
        return Some(format!("its first line is not a checkpoint header ({how})"));
    };
    let version = v.get("rodyman_lutgen_checkpoint").and_then(|x| x.as_u64());
    if version != Some(CHECKPOINT_VERSION) {
        return Some(match version {
            Some(1) => "was written by an older generator, whose header does not record the state \
                 count and the shard split it was made for, so its transitions cannot be \
                 checked against this run's: delete it (or rerun it with the generator that \
                 wrote it)"
                .to_string(),
            other => format!(
                "has header version {other:?}, this generator writes {CHECKPOINT_VERSION} ({how})"
            ),
        });
    }
    if v.get("scenario").and_then(|x| x.as_str()) != Some(scn.to_toml().as_str()) {
        return Some(
            "was written for another scenario (delete it or use the same scenario)".to_string(),
        );
    }
    let field = |k: &str| v.get(k).and_then(|x| x.as_u64()).map(|x| x as usize);
    if field("states") != Some(n_states) {
        return Some(format!(
            "was written for {} states, this run asks for {n_states} (--states): the state \
             indices need not mean the same states (seeds after the expansion move them); \
             {how}, here --states {0}",
            field("states").map_or("an unknown number of".to_string(), |n| n.to_string()),
        ));
    }
    let (shards, shard) = (field("shards"), field("shard"));
    if (shards, shard) != (Some(spec.shards), Some(spec.shard)) {
        let theirs = match (shards, shard) {
            (Some(n), Some(i)) => format!("shard {i} of {n}"),
            _ => "an unknown shard split".to_string(),
        };
        return Some(format!(
            "was written for {theirs}, this run is shard {} of {}: {how} (--shards, --shard)",
            spec.shard, spec.shards
        ));
    }
    None
}

impl Checkpoint {
    fn open(
        path: &Path,
        scn: &Scenario,
        n_states: usize,
        spec: ShardSpec,
    ) -> Result<Checkpoint, LutgenError> {
        let ps = path.display().to_string();
        let err = |m: String| LutgenError::Checkpoint {
            path: ps.clone(),
            message: m,
        };
        let header = header_line(scn, n_states, spec);
        let mut done = BTreeMap::new();
        let mut diverged = BTreeMap::new();
        let mut valid_len = 0u64;
        if path.exists() {
            let f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
            let mut r = std::io::BufReader::new(f);
            let mut line = String::new();
            let mut first = true;
            loop {
                line.clear();
                let n = r.read_line(&mut line).map_err(|e| err(e.to_string()))?;
                if n == 0 {
                    break;
                }
                if !line.ends_with('\n') {
                    // Torn last line of an interrupted write: dropped, overwritten below.
                    break;
                }
                let text = line.trim_end();
                if first {
                    if text != header {
                        let why = header_mismatch(text, scn, n_states, spec).unwrap_or_else(|| {
                            "has a header in another layout (delete it to start afresh)".into()
                        });
                        return Err(err(why));
                    }
                    first = false;
                } else if let Some(e) = parse_entry(text) {
                    done.insert((e.state, e.action), e);
                } else if let Some(d) = parse_diverged(text) {
                    diverged.insert((d.state, d.action), d.message);
                } else {
                    return Err(err(format!(
                        "line {} is not a transition record",
                        done.len() + diverged.len() + 2
                    )));
                }
                valid_len += n as u64;
            }
        }
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(false)
            .write(true)
            .truncate(false)
            .open(path)
            .map_err(|e| err(e.to_string()))?;
        file.set_len(valid_len).map_err(|e| err(e.to_string()))?;
        use std::io::Seek;
        file.seek(std::io::SeekFrom::End(0))
            .map_err(|e| err(e.to_string()))?;
        if valid_len == 0 {
            writeln!(file, "{header}").map_err(|e| err(e.to_string()))?;
        }
        Ok(Checkpoint {
            path: ps,
            file,
            done,
            diverged,
        })
    }

    fn write_line(&mut self, line: &serde_json::Value) -> Result<(), LutgenError> {
        writeln!(self.file, "{line}")
            .and_then(|_| self.file.flush())
            .map_err(|x| LutgenError::Checkpoint {
                path: self.path.clone(),
                message: x.to_string(),
            })
    }

    fn record_diverged(&mut self, d: &DivergedPass) -> Result<(), LutgenError> {
        self.write_line(&serde_json::json!({
            "state": d.state,
            "action": d.action,
            "diverged": d.message,
        }))?;
        self.diverged.insert((d.state, d.action), d.message.clone());
        Ok(())
    }

    fn record(&mut self, e: &Entry) -> Result<(), LutgenError> {
        let r = &e.result;
        let line = serde_json::json!({
            "state": e.state,
            "action": e.action,
            "radii": bits(&r.radii),
            "pose": bits(&[r.center[0], r.center[1], r.theta, r.thickness]),
            "wall_seconds": e.wall_seconds,
            "particle_steps": e.particle_steps,
        });
        self.write_line(&line)?;
        self.done.insert((e.state, e.action), e.clone());
        Ok(())
    }
}

fn parse_diverged(text: &str) -> Option<DivergedPass> {
    let v: serde_json::Value = serde_json::from_str(text).ok()?;
    Some(DivergedPass {
        state: v.get("state")?.as_u64()? as usize,
        action: v.get("action")?.as_u64()? as usize,
        message: v.get("diverged")?.as_str()?.to_string(),
    })
}

fn parse_entry(text: &str) -> Option<Entry> {
    let v: serde_json::Value = serde_json::from_str(text).ok()?;
    let radii = unbits(v.get("radii")?)?;
    let pose = unbits(v.get("pose")?)?;
    if pose.len() != 4 || radii.len() < 3 {
        return None;
    }
    Some(Entry {
        state: v.get("state")?.as_u64()? as usize,
        action: v.get("action")?.as_u64()? as usize,
        result: DoughShape {
            center: [pose[0], pose[1]],
            theta: pose[2],
            radii,
            thickness: pose[3],
        },
        wall_seconds: v.get("wall_seconds")?.as_f64()?,
        particle_steps: v.get("particle_steps")?.as_u64()?,
    })
}

/// The extended table's transition (state, action), if it has one from a state it holds.
fn from_table(base: Option<&Base>, (s, a): (usize, usize)) -> Option<&DoughShape> {
    base.filter(|b| s < b.states.len())
        .and_then(|b| b.transitions.get(&(s, a)))
}

/// Runs (or resumes) one shard: discovers the `n_states` states, then simulates this shard's
/// transitions not yet in `checkpoint`, reporting progress after each.
pub fn run_shard(
    scn: &Scenario,
    spec: ShardSpec,
    n_states: usize,
    checkpoint: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<ShardOutput, LutgenError> {
    run_shard_extending(scn, spec, n_states, checkpoint, None, progress)
}

/// [`run_shard`], extending `base` (a table made with a scenario [`check_extension`] accepted):
/// discovery must find the table's states in their places ([`LutgenError::BaseStateMoved`]
/// otherwise, before any of the table is used for that state), and a transition the table has
/// is taken from it (and written to the checkpoint) instead of simulated.
pub fn run_shard_extending(
    scn: &Scenario,
    spec: ShardSpec,
    n_states: usize,
    checkpoint: &Path,
    base: Option<&Base>,
    progress: &mut dyn FnMut(Progress),
) -> Result<ShardOutput, LutgenError> {
    spec.validate()?;
    scn.validate().map_err(|e| LutgenError::Transition {
        state: 0,
        action: 0,
        source: e.into(),
    })?;
    let mut ck = Checkpoint::open(checkpoint, scn, n_states, spec)?;
    let na = scn.lut.heights_m.len() * scn.lut.angles_deg.len();
    let mut simulated = 0usize;
    let run = |ck: &mut Checkpoint,
               states: &[DoughShape],
               s: usize,
               a: usize,
               simulated: &mut usize|
     -> Result<Option<Entry>, LutgenError> {
        if let Some(e) = ck.done.get(&(s, a)) {
            return Ok(Some(e.clone()));
        }
        if ck.diverged.contains_key(&(s, a)) {
            return Ok(None);
        }
        // `states[s]` was checked equal to the table's state s when it was found (`kept`); a
        // transition of the table from a state it does not hold is never taken.
        if let Some(r) = from_table(base, (s, a)) {
            let e = Entry {
                state: s,
                action: a,
                result: r.clone(),
                wall_seconds: 0.0,
                particle_steps: 0,
            };
            ck.record(&e)?;
            return Ok(Some(e));
        }
        let fail = |source| LutgenError::Transition {
            state: s,
            action: a,
            source,
        };
        let start = start_shape(scn, states, s);
        let action = action_of(scn, a);
        // One simulation on the scenario's lattice, or, with `lut.lattice_turns_deg`, one per
        // turn and the mean footprint: at 3 mm one lattice's result lies 0.04-0.08 (1 - IoU)
        // from another's for the same pass (examples/smoothness.rs). The mean of one result is
        // that result.
        let own = [scn.lattice_turn_deg];
        let turns = if scn.lut.lattice_turns_deg.is_empty() {
            &own[..]
        } else {
            &scn.lut.lattice_turns_deg[..]
        };
        let mut results = Vec::with_capacity(turns.len());
        let (mut wall, mut steps) = (0.0, 0u64);
        for &t in turns {
            let turned = Scenario {
                lattice_turn_deg: t,
                ..scn.clone()
            };
            let out = match simulate_transition(&turned, &start, action) {
                Ok(out) => out,
                Err(e @ TransitionError::Diverged { .. }) => {
                    ck.record_diverged(&DivergedPass {
                        state: s,
                        action: a,
                        message: e.to_string(),
                    })?;
                    *simulated += 1;
                    return Ok(None);
                }
                Err(e) => return Err(fail(e)),
            };
            results.push(out.result);
            wall += out.wall_seconds;
            steps += out.stats.particle_steps;
        }
        let result = mean_footprint(&results, 0.25 * scn.solver.spacing(), scn.n_radii)
            .map_err(|e| fail(TransitionError::Dough(e)))?;
        let e = Entry {
            state: s,
            action: a,
            result,
            wall_seconds: wall,
            particle_steps: steps,
        };
        ck.record(&e)?;
        *simulated += 1;
        Ok(Some(e))
    };
    // Discovery: the ball, the seeds, then breadth-first expansion (or, with
    // `seeds_after_expansion`, the expansion up to the seeds' room, then the seeds).
    let novel = |states: &[DoughShape], chi: &DoughShape| {
        states
            .iter()
            .all(|s| shape_distance(s, chi, scn.lut.beta) > scn.lut.min_similarity)
    };
    // Every state found is checked against the extended table's at its place, before any
    // transition of the table is taken for it.
    let kept = |states: &[DoughShape]| -> Result<(), LutgenError> {
        let index = states.len() - 1;
        match base.and_then(|b| b.states.get(index)) {
            Some(b) if *b != states[index] => Err(LutgenError::BaseStateMoved { index }),
            _ => Ok(()),
        }
    };
    let add_seeds = |states: &mut Vec<DoughShape>| -> Result<(), LutgenError> {
        for seed in &scn.lut.seeds {
            let chi = seed.local();
            if states.len() < n_states && novel(states, &chi) {
                states.push(chi);
                kept(states)?;
            }
        }
        Ok(())
    };
    // The expansion's place (state expanded, next action of the list), so that a second call
    // resumes where the first stopped.
    let (mut frontier, mut next) = (0usize, 0usize);
    let mut tried = 0usize;
    let mut expand = |states: &mut Vec<DoughShape>, goal: usize| -> Result<(), LutgenError> {
        while states.len() < goal && frontier < states.len() {
            if next == scn.lut.expansion.len() {
                (frontier, next) = (frontier + 1, 0);
                continue;
            }
            let [h, ang] = scn.lut.expansion[next];
            next += 1;
            let a = action_index(scn, h, ang);
            let e = run(&mut ck, states, frontier, a, &mut simulated)?;
            tried += 1;
            progress(Progress {
                done: tried,
                total: n_states * na,
                simulated,
                to_simulate: 0,
                discovering: true,
            });
            // A diverged expansion pass finds no state.
            if let Some(chi) = e.map(|e| e.result.local()) {
                if novel(states, &chi) {
                    states.push(chi);
                    kept(states)?;
                }
            }
        }
        Ok(())
    };
    let mut states = vec![scn.dough.describe(scn.n_radii)];
    kept(&states)?;
    if scn.lut.seeds_after_expansion {
        // At least the ball stays: `states` counts it.
        expand(
            &mut states,
            n_states.saturating_sub(scn.lut.seeds.len()).max(1),
        )?;
    }
    add_seeds(&mut states)?;
    expand(&mut states, n_states)?;
    if states.len() < n_states {
        return Err(LutgenError::TooFewStates {
            found: states.len(),
            wanted: n_states,
        });
    }
    // This shard's slice.
    let mine: Vec<(usize, usize)> = (0..n_states * na)
        .filter(|&k| spec.owns(k))
        .map(|k| (k / na, k % na))
        .collect();
    let total = mine.len();
    let mut to_simulate = mine
        .iter()
        .filter(|k| {
            !ck.done.contains_key(k)
                && !ck.diverged.contains_key(k)
                && from_table(base, **k).is_none()
        })
        .count();
    let mut entries = Vec::with_capacity(total);
    for (i, &(s, a)) in mine.iter().enumerate() {
        let before = simulated;
        if let Some(e) = run(&mut ck, &states, s, a, &mut simulated)? {
            entries.push(e);
        }
        to_simulate = to_simulate.saturating_sub(simulated - before);
        progress(Progress {
            done: i + 1,
            total,
            simulated,
            to_simulate,
            discovering: false,
        });
    }
    let diverged = ck
        .diverged
        .iter()
        .map(|(&(state, action), message)| DivergedPass {
            state,
            action,
            message: message.clone(),
        })
        .collect();
    Ok(ShardOutput {
        states,
        entries,
        diverged,
        simulated,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Scenario {
        let mut s = Scenario {
            dough: InitialShape::Ball { volume: 20e-6 },
            ..Scenario::default()
        };
        s.solver.particle_radius = 0.003;
        s.pin.rest_time = 0.0;
        s.pin.speed = 0.3;
        s.lut.heights_m = vec![0.008, 0.012];
        s.lut.angles_deg = vec![0.0, 90.0];
        s.lut.states = 2;
        s.lut.expansion = vec![[0.008, 0.0], [0.012, 90.0]];
        s.lut.min_similarity = 0.0;
        s
    }

    #[test]
    fn a_log_gets_a_line_every_ten_passes_or_every_minute_whichever_first() {
        use std::time::{Duration, Instant};
        let t0 = Instant::now();
        let at = |s: u64| t0 + Duration::from_secs(s);
        let report = |done: usize, simulated: usize| Progress {
            done,
            total: 5000,
            simulated,
            to_simulate: 5000 - simulated,
            discovering: false,
        };
        // Fast passes (1 s each): a line at the first report, then every 10 simulated ones,
        // not every 500 (a tenth of the shard).
        let mut log = ProgressLog::new(t0);
        let lines: Vec<usize> = (1..=35)
            .filter(|&k| log.due(&report(k, k), at(k as u64)))
            .collect();
        assert_eq!(lines, vec![1, 11, 21, 31]);
        // Slow passes (40 s each): the minute comes first.
        let mut log = ProgressLog::new(t0);
        let lines: Vec<usize> = (1..=6)
            .filter(|&k| log.due(&report(k, k), at(40 * k as u64)))
            .collect();
        assert_eq!(lines, vec![1, 3, 5]);
        // A checkpoint replayed at once (nothing simulated) gives no line per ten, but the end
        // of the shard does.
        let mut log = ProgressLog::new(t0);
        let replay: Vec<usize> = (1..=5000).filter(|&k| log.due(&report(k, 0), t0)).collect();
        assert_eq!(replay, vec![1, 5000]);
        // The discovery's reports start a phase of their own.
        let mut log = ProgressLog::new(t0);
        let mut d = report(1, 1);
        d.discovering = true;
        assert!(log.due(&d, t0));
        assert!(log.due(&report(2, 2), t0));
        assert!(!log.due(&report(3, 3), t0));
    }

    #[test]
    fn a_bad_shard_split_is_refused() {
        for (shards, shard) in [(0, 0), (2, 2)] {
            assert!(matches!(
                ShardSpec { shards, shard }.validate(),
                Err(LutgenError::BadShard { .. })
            ));
        }
    }

    #[test]
    fn an_interrupted_shard_resumes_from_its_checkpoint_with_the_same_bits() {
        let scn = tiny();
        let dir = TestDir::new("ck");
        let ck = dir.join("a.ckpt");
        let spec = ShardSpec {
            shards: 2,
            shard: 1,
        };
        let full = run_shard(&scn, spec, 2, &ck, &mut |_| {}).unwrap();
        assert_eq!(full.entries.len(), 4);
        // Cut the checkpoint after its second record and tear the next one in half.
        let text = std::fs::read_to_string(&ck).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let torn = format!(
            "{}\n{}\n{}\n{}",
            lines[0],
            lines[1],
            lines[2],
            &lines[3][..10]
        );
        std::fs::write(&ck, torn).unwrap();
        let mut shard_progress = Vec::new();
        let resumed = run_shard(&scn, spec, 2, &ck, &mut |p| {
            if !p.discovering {
                shard_progress.push(p);
            }
        })
        .unwrap();
        assert!(resumed.simulated >= 1 && resumed.simulated < full.simulated);
        // What is left to simulate counts down to 0 by one per pass simulated, and never counts
        // the checkpoint's entries: after the first report it plus the simulated passes is the
        // run's total.
        let last = shard_progress.last().unwrap();
        assert_eq!((last.done, last.to_simulate), (4, 0));
        for p in &shard_progress {
            assert_eq!(p.to_simulate + p.simulated, resumed.simulated, "{p:?}");
        }
        assert_eq!(resumed.states, full.states);
        for (a, b) in resumed.entries.iter().zip(&full.entries) {
            assert_eq!(
                (a.state, a.action, &a.result),
                (b.state, b.action, &b.result)
            );
        }
        // A checkpoint of another scenario is refused.
        let mut other = scn.clone();
        other.pin.speed = 0.2;
        let e = run_shard(&other, spec, 2, &ck, &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("another scenario"), "{e}");
    }

    #[test]
    fn a_checkpoint_of_another_state_count_or_shard_split_is_refused_saying_how_to_go_on() {
        use hw_config::dough::DoughShape;
        // The reviewer's case: a seed after the expansion. With 2 states the seed is state 1;
        // with 3, state 1 is the first expansion result and the seed state 2, so resuming the
        // 2-state checkpoint with 3 states took the seed's passes for the expanded state's.
        let mut scn = tiny();
        scn.lut.min_similarity = 0.005;
        let sheet = DoughShape::ellipse([0.03, -0.02], 0.05, 0.03, 0.7, scn.n_radii, 0.008);
        scn.lut.seeds = vec![sheet];
        scn.lut.seeds_after_expansion = true;
        let dir = TestDir::new("ck_states");
        let ck = dir.join("c.ckpt");
        // Shard 0 of 8: transition (0, 0) only; 2 states need no expansion pass.
        let spec = ShardSpec {
            shards: 8,
            shard: 0,
        };
        let two = run_shard(&scn, spec, 2, &ck, &mut |_| {}).unwrap();
        assert_eq!(two.simulated, 1);
        let header = std::fs::read_to_string(&ck).unwrap();
        let bytes = header.len();
        let e = run_shard(&scn, spec, 3, &ck, &mut |_| {}).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, LutgenError::Checkpoint { .. }), "{msg}");
        assert!(
            msg.contains("written for 2 states, this run asks for 3")
                && msg.contains("delete the checkpoint")
                && msg.contains("--states 2")
                && msg.contains("c.ckpt"),
            "{msg}"
        );
        // Another shard split of the same states is refused too.
        for other in [
            ShardSpec {
                shards: 4,
                shard: 0,
            },
            ShardSpec {
                shards: 8,
                shard: 1,
            },
        ] {
            let msg = run_shard(&scn, other, 2, &ck, &mut |_| {})
                .unwrap_err()
                .to_string();
            assert!(
                msg.contains("written for shard 0 of 8")
                    && msg.contains(&format!(
                        "this run is shard {} of {}",
                        other.shard, other.shards
                    ))
                    && msg.contains("delete the checkpoint"),
                "{msg}"
            );
        }
        // A refused run leaves the checkpoint as it was, and the same options resume it.
        assert_eq!(std::fs::read_to_string(&ck).unwrap().len(), bytes);
        let again = run_shard(&scn, spec, 2, &ck, &mut |_| {}).unwrap();
        assert_eq!((again.simulated, again.entries), (0, two.entries));
        // A checkpoint of the version-1 layout (scenario only) cannot be checked: refused.
        let old = dir.join("old.ckpt");
        let v1 = serde_json::json!({"rodyman_lutgen_checkpoint": 1, "scenario": scn.to_toml()});
        std::fs::write(&old, format!("{v1}\n")).unwrap();
        let msg = run_shard(&scn, spec, 2, &old, &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("older generator") && msg.contains("delete it"),
            "{msg}"
        );
    }

    #[test]
    fn a_complete_line_that_is_not_a_record_amid_the_checkpoint_is_refused_naming_its_line() {
        use hw_config::dough::DoughShape;
        // A torn last line is what a killed write leaves, and is dropped. A complete line that
        // is not a record, with records after it, is damage: the run stops and says where,
        // rather than skipping it (its transition silently simulated again) or cutting the file
        // there (the records after it lost).
        let scn = tiny();
        let spec = ShardSpec::ALL;
        let dir = TestDir::new("ck_corrupt");
        let good = dir.join("good.ckpt");
        {
            let mut ck = Checkpoint::open(&good, &scn, 2, spec).unwrap();
            ck.record(&Entry {
                state: 0,
                action: 0,
                result: DoughShape::disk([0.0, 0.0], 0.05, scn.n_radii, 0.01),
                wall_seconds: 1.0,
                particle_steps: 10,
            })
            .unwrap();
            for action in [1, 2] {
                ck.record_diverged(&DivergedPass {
                    state: 0,
                    action,
                    message: "the pass diverged".into(),
                })
                .unwrap();
            }
        }
        let text = std::fs::read_to_string(&good).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4, "{text}");
        // Without the bad line the same records open (the header and the records are sound, so
        // only the inserted line can be what is refused below).
        let ck = Checkpoint::open(&good, &scn, 2, spec).unwrap();
        assert_eq!((ck.done.len(), ck.diverged.len()), (1, 2));
        drop(ck);
        // Line 4, after the header, a record and a diverged record; one record follows it.
        for (name, bad) in [
            ("text", "state,action,radii".to_string()),
            ("empty", String::new()),
            (
                "a record without its pose",
                lines[1].replace("\"pose\"", "\"p\""),
            ),
            (
                "radii not as bits",
                lines[1].replace("\"radii\":[\"", "\"radii\":[\"zz"),
            ),
            (
                "a diverged record without its message",
                r#"{"state":0,"action":3}"#.into(),
            ),
        ] {
            let ck = dir.join("bad.ckpt");
            let text = format!(
                "{}\n{}\n{}\n{bad}\n{}\n",
                lines[0], lines[1], lines[2], lines[3]
            );
            std::fs::write(&ck, &text).unwrap();
            match run_shard(&scn, spec, 2, &ck, &mut |_| {}) {
                Err(LutgenError::Checkpoint { path, message }) => {
                    assert_eq!(message, "line 4 is not a transition record", "{name}");
                    assert_eq!(path, ck.display().to_string(), "{name}");
                }
                other => panic!(
                    "{name}: expected a checkpoint error, got {:?}",
                    other.map(|o| o.simulated)
                ),
            }
            assert_eq!(
                std::fs::read_to_string(&ck).unwrap(),
                text,
                "{name}: a refused checkpoint is left as it was"
            );
        }
    }

    #[test]
    fn a_checkpoint_header_of_another_layout_or_version_or_none_at_all_is_refused_saying_so() {
        let scn = tiny();
        let spec = ShardSpec::ALL;
        let dir = TestDir::new("ck_layout");
        let ours: serde_json::Value = serde_json::from_str(&header_line(&scn, 2, spec)).unwrap();
        // Every field this run checks agrees, but the line is not the one it writes (a field
        // another generator added): its records may mean something else, so it is not trusted.
        let mut extra = ours.clone();
        extra["written_by"] = "another generator".into();
        let mut v3 = ours.clone();
        v3["rodyman_lutgen_checkpoint"] = 3.into();
        let without = |key: &str| {
            let mut v = ours.clone();
            v.as_object_mut().unwrap().remove(key);
            v.to_string()
        };
        for (name, first, says) in [
            (
                "extra field",
                extra.to_string(),
                "has a header in another layout (delete it".to_string(),
            ),
            (
                "not a header",
                "state,action,radii".to_string(),
                "its first line is not a checkpoint header (delete the checkpoint".to_string(),
            ),
            (
                "version 3",
                v3.to_string(),
                format!("this generator writes {CHECKPOINT_VERSION} (delete the checkpoint"),
            ),
            (
                "no state count",
                without("states"),
                "written for an unknown number of states".to_string(),
            ),
            (
                "no shard split",
                without("shard"),
                "written for an unknown shard split".to_string(),
            ),
        ] {
            let ck = dir.join("h.ckpt");
            let text = format!("{first}\n");
            std::fs::write(&ck, &text).unwrap();
            match run_shard(&scn, spec, 2, &ck, &mut |_| {}) {
                Err(LutgenError::Checkpoint { path, message }) => {
                    assert!(message.contains(&says), "{name}: {message}");
                    assert_eq!(path, ck.display().to_string(), "{name}");
                }
                other => panic!(
                    "{name}: expected a checkpoint error, got {:?}",
                    other.map(|o| o.simulated)
                ),
            }
            assert_eq!(std::fs::read_to_string(&ck).unwrap(), text, "{name}");
        }
        // This run's own header, read back the same way, opens: the refusals above are the
        // layout's, not of any header that went through serde_json.
        let ck = dir.join("ours.ckpt");
        std::fs::write(&ck, format!("{ours}\n")).unwrap();
        assert!(Checkpoint::open(&ck, &scn, 2, spec).is_ok());
    }

    #[test]
    fn with_lattice_turns_an_entry_is_the_mean_footprint_of_the_turned_runs() {
        let mut scn = tiny();
        scn.lut.heights_m = vec![0.008];
        scn.lut.angles_deg = vec![0.0];
        scn.lut.states = 1;
        scn.lut.lattice_turns_deg = vec![0.0, 45.0];
        let dir = TestDir::new("turns");
        let ck = dir.join("t.ckpt");
        let out = run_shard(&scn, ShardSpec::ALL, 1, &ck, &mut |_| {}).unwrap();
        assert_eq!(out.entries.len(), 1);
        let runs: Vec<_> = [0.0, 45.0]
            .iter()
            .map(|&t| {
                let turned = Scenario {
                    lattice_turn_deg: t,
                    ..scn.clone()
                };
                simulate_transition(&turned, &scn.dough, action_of(&scn, 0)).unwrap()
            })
            .collect();
        let shapes: Vec<_> = runs.iter().map(|r| r.result.clone()).collect();
        // The two lattices really are two samplings of the pass, and the entry is their mean.
        assert_ne!(shapes[0], shapes[1]);
        let mean = mean_footprint(&shapes, 0.25 * scn.solver.spacing(), scn.n_radii).unwrap();
        assert_eq!(out.entries[0].result, mean);
        assert_eq!(
            out.entries[0].particle_steps,
            runs.iter().map(|r| r.stats.particle_steps).sum::<u64>()
        );
    }

    #[test]
    fn seed_states_follow_the_ball_in_the_local_frame_and_near_duplicates_are_dropped() {
        use hw_config::dough::DoughShape;
        let mut scn = tiny();
        scn.lut.min_similarity = 0.005;
        let n = scn.n_radii;
        let sheet = DoughShape::ellipse([0.03, -0.02], 0.05, 0.03, 0.7, n, 0.008);
        let nearly_the_same = DoughShape {
            thickness: sheet.thickness * 1.0001,
            ..sheet.clone()
        };
        let disk = DoughShape::disk([0.0, 0.0], 0.04, n, 0.006);
        scn.lut.seeds = vec![sheet.clone(), nearly_the_same, disk.clone()];
        scn.lut.states = 3;
        scn.validate().unwrap();
        // The seeds travel in the scenario's TOML, i.e. in the LUT header.
        let back = Scenario::from_toml_str(&scn.to_toml(), "round trip").unwrap();
        assert_eq!(back.lut.seeds, scn.lut.seeds);
        let dir = TestDir::new("seeds");
        // One transition of the 12 (state 0, action 0): discovery needs no simulation here.
        let spec = ShardSpec {
            shards: 12,
            shard: 0,
        };
        let out = run_shard(&scn, spec, 3, &dir.join("s.ckpt"), &mut |_| {}).unwrap();
        assert_eq!(out.states.len(), 3);
        assert_eq!(out.states[1], sheet.local());
        assert_eq!(out.states[2], disk.local());
        assert_eq!(out.simulated, 1);
    }

    #[test]
    fn seeds_after_the_expansion_leave_the_expanded_states_in_their_places() {
        use hw_config::dough::DoughShape;
        let mut scn = tiny();
        scn.lut.min_similarity = 0.005;
        let n = scn.n_radii;
        let dir = TestDir::new("seeds_after");
        // The plain table of 2 states: the ball and its first expansion result.
        let mut plain = scn.clone();
        plain.lut.states = 2;
        let spec = ShardSpec {
            shards: 8,
            shard: 0,
        };
        let base = run_shard(&plain, spec, 2, &dir.join("p.ckpt"), &mut |_| {}).unwrap();
        assert_eq!(base.states.len(), 2);
        // One seed after the expansion: the expanded states keep their places, the seed follows.
        let sheet = DoughShape::ellipse([0.03, -0.02], 0.05, 0.03, 0.7, n, 0.008);
        scn.lut.seeds = vec![sheet.clone()];
        scn.lut.seeds_after_expansion = true;
        scn.lut.states = 3;
        scn.validate().unwrap();
        let back = Scenario::from_toml_str(&scn.to_toml(), "round trip").unwrap();
        assert!(back.lut.seeds_after_expansion);
        let spec = ShardSpec {
            shards: 12,
            shard: 0,
        };
        let out = run_shard(&scn, spec, 3, &dir.join("a.ckpt"), &mut |_| {}).unwrap();
        assert_eq!(out.states[..2], base.states[..]);
        assert_eq!(out.states[2], sheet.local());
        // Seeds first (the default) steer the expansion: the seed takes the second place.
        scn.lut.seeds_after_expansion = false;
        let first = run_shard(&scn, spec, 3, &dir.join("f.ckpt"), &mut |_| {}).unwrap();
        assert_eq!(first.states[1], sheet.local());
        // A seed that duplicates the ball is dropped, and the expansion resumes with the next
        // action of its list on the ball, not with the next state.
        scn.lut.seeds = vec![scn.dough.describe(n)];
        scn.lut.seeds_after_expansion = true;
        let dup = run_shard(&scn, spec, 3, &dir.join("d.ckpt"), &mut |_| {}).unwrap();
        assert_eq!(dup.states[..2], base.states[..]);
        let [h, ang] = scn.lut.expansion[1];
        let second = simulate_transition(
            &scn,
            &start_shape(&scn, &dup.states, 0),
            action_of(&scn, action_index(&scn, h, ang)),
        )
        .unwrap();
        assert_eq!(dup.states[2], second.result.local());
    }

    #[test]
    fn a_diverged_pass_is_left_out_and_recorded_and_a_resumed_run_does_not_retry_it() {
        // A pin at 1 mm/s puts the divergence limit at 1 cm/s, which the ball falling onto the
        // plate exceeds in its first step: every pass diverges (transition.rs has the case).
        let mut scn = tiny();
        scn.pin.speed = 1e-3;
        scn.lut.states = 1;
        let dir = TestDir::new("diverged");
        let ck = dir.join("d.ckpt");
        let out = run_shard(&scn, ShardSpec::ALL, 1, &ck, &mut |_| {}).unwrap();
        assert!(out.entries.is_empty());
        let pairs: Vec<_> = out.diverged.iter().map(|d| (d.state, d.action)).collect();
        assert_eq!(pairs, vec![(0, 0), (0, 1), (0, 2), (0, 3)]);
        assert_eq!(out.simulated, 4);
        for d in &out.diverged {
            assert!(d.message.contains("the pass diverged"), "{}", d.message);
        }
        let again = run_shard(&scn, ShardSpec::ALL, 1, &ck, &mut |_| {}).unwrap();
        assert_eq!(again.simulated, 0);
        assert_eq!(again.diverged, out.diverged);
        // In discovery a diverged expansion pass finds no state.
        scn.lut.states = 2;
        let e = run_shard(&scn, ShardSpec::ALL, 2, &dir.join("e.ckpt"), &mut |_| {}).unwrap_err();
        assert!(
            matches!(
                e,
                LutgenError::TooFewStates {
                    found: 1,
                    wanted: 2
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn a_seed_with_the_wrong_number_of_radii_is_refused_by_name() {
        let mut scn = tiny();
        scn.lut.seeds = vec![hw_config::dough::DoughShape::disk(
            [0.0, 0.0],
            0.04,
            12,
            0.006,
        )];
        let e = scn.validate().unwrap_err().to_string();
        assert!(e.contains("lut.seeds[0] has 12 radii"), "{e}");
        let mut scn = tiny();
        let mut bad = hw_config::dough::DoughShape::disk([0.0, 0.0], 0.04, scn.n_radii, 0.006);
        bad.thickness = f64::NAN;
        scn.lut.seeds = vec![bad];
        let e = scn.validate().unwrap_err().to_string();
        assert!(e.contains("lut.seeds[0]"), "{e}");
    }

    /// A fresh directory for one test's files, removed when the test ends, passed or failed
    /// (removing it at the end of the test body left a failed test's files in the temp dir).
    /// Named by the test and the process, so parallel tests and concurrent runs never share
    /// one. (tempfile is not a dependency of this crate.)
    struct TestDir(std::path::PathBuf);

    impl TestDir {
        fn new(name: &str) -> TestDir {
            let dir = std::env::temp_dir().join(format!("lutgen_{name}_{}", std::process::id()));
            // What a killed run left under a pid that has come round again.
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            TestDir(dir)
        }
    }

    impl std::ops::Deref for TestDir {
        type Target = std::path::Path;

        fn deref(&self) -> &std::path::Path {
            &self.0
        }
    }

    impl Drop for TestDir {
        fn drop(&mut self) {
            // Runs while a failed test unwinds too.
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}
