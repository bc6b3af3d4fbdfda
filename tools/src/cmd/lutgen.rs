//! `rodyman lutgen` (DESIGN.md sections 7-9): the transition LUT from the SPH simulator.
//!
//! - `lutgen [--scenario FILE] [--out FILE] [--shards N --shard I] [--states K] [--checkpoint F]
//!   [--figures DIR] [--extend TABLE]`: generates (or resumes) one shard and writes it as a LUT
//!   file; with `--extend`, a table with more states than TABLE, taking TABLE's transitions;
//! - `lutgen merge OUT SHARD...`: joins shard files into one table;
//! - `lutgen info FILE [--json]`: states, actions, grids and simulator parameters of a table;
//! - `lutgen validate [--json] [--coarse] [--case NAME]... [--solver coupled|split | --scenario
//!   FILE] [--stokes N] [--wall-pressure-factor F]`: the simulator against theory.
//!
//! The generator itself is `dough_sim::lutgen`; this module turns its output into the file format
//! of `planner::lut` and shows progress (indicatif, stderr). JSON goes to stdout.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Parser;
use dough_sim::lutgen::{check_extension, run_shard_extending, Base, ShardOutput, ShardSpec};
use dough_sim::scenario::Scenario;
use dough_sim::sph::SolverParams;
use dough_sim::validate::{run_case_with, Level, CASES};
use planner::lut::{ActionGrid, Lut, LutBuilder, LutHeader};

#[derive(Parser, Debug)]
#[command(
    about = "Generate the transition LUT with the SPH dough simulator (one shard or all)",
    after_help = "Other forms (each with its own --help):\n  \
                  rodyman lutgen merge OUT SHARD...   join shard files into one table\n  \
                  rodyman lutgen info FILE            states, grid, parameters of a table\n  \
                  rodyman lutgen validate [--coarse]  the simulator against theory"
)]
struct GenArgs {
    /// Scenario TOML (default: the built-in chapter scenario, 1.25 mm particles, coupled solve).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Output LUT file.
    #[arg(long, default_value = "rodyman.lut")]
    out: PathBuf,
    /// Number of shards N.
    #[arg(long, default_value_t = 1)]
    shards: usize,
    /// This shard I (0-based).
    #[arg(long, default_value_t = 0)]
    shard: usize,
    /// States in the table (default: the scenario's lut.states).
    #[arg(long)]
    states: Option<usize>,
    /// Checkpoint file (default: OUT.ckpt); an existing one is resumed.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Write a PNG figure of the first transition of each state here.
    #[arg(long)]
    figures: Option<PathBuf>,
    /// Extend this table: the scenario must be the table's with more states and seeds appended
    /// (after the expansion, `lut.seeds_after_expansion`); the table's transitions are taken, not
    /// simulated again, so only the new states' passes (and the table's missing ones) run.
    #[arg(long)]
    extend: Option<PathBuf>,
}

#[derive(Parser, Debug)]
#[command(about = "Merge LUT shards into one table")]
struct MergeArgs {
    /// Output LUT file.
    out: PathBuf,
    /// Shard files.
    #[arg(required = true)]
    shards: Vec<PathBuf>,
}

#[derive(Parser, Debug)]
#[command(about = "Describe a LUT file")]
struct InfoArgs {
    /// LUT file.
    file: PathBuf,
    /// JSON output (the only format; accepted for symmetry with the other commands).
    #[arg(long)]
    json: bool,
}

#[derive(Parser, Debug)]
#[command(about = "Check the simulator against theory; exits non-zero when a case fails")]
struct ValidateArgs {
    /// JSON output (the only format).
    #[arg(long)]
    json: bool,
    /// Coarse resolution (seconds per case, what the tests run) instead of fine (minutes).
    #[arg(long)]
    coarse: bool,
    /// Run only these cases (volume, stefan_squeeze, gravity_slump, calendering_exit).
    #[arg(long = "case")]
    cases: Vec<String>,
    /// Solver: `coupled` (Uzawa pressure-viscosity coupling, SolverParams::coupled, which the
    /// shipped LUT is made with) or `split` (viscosity then IISPH, the defaults).
    #[arg(long, value_enum, default_value_t = SolverChoice::Coupled, conflicts_with = "scenario")]
    solver: SolverChoice,
    /// Take the solver's numerical settings from this scenario (its [solver] table), e.g. the
    /// shipped LUT's tools/scenarios/default_lut.toml; each case sets its own particle radius
    /// and gravity, and its theory uses the scenario's density and viscosity.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Override: Uzawa iterations per step (solver option `stokes_iterations`; 0 = split).
    #[arg(long)]
    stokes: Option<usize>,
    /// Override: weight of a wall's mirrored pressure (`wall_pressure_factor`, 1 to 2).
    #[arg(long)]
    wall_pressure_factor: Option<f64>,
}

/// Named solver settings of `lutgen validate`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum SolverChoice {
    /// SolverParams::coupled().
    Coupled,
    /// SolverParams::default().
    Split,
}

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    match args.first().map(String::as_str) {
        Some("merge") => merge(crate::cli::parse("lutgen merge", &args[1..])?),
        Some("info") => info(crate::cli::parse("lutgen info", &args[1..])?),
        Some("validate") => validate(crate::cli::parse("lutgen validate", &args[1..])?),
        _ => generate(crate::cli::parse("lutgen", args)?),
    }
}

/// The planner's table of a shard's output. Its simulator parameters are the scenario as the
/// table was made: `lut.states` is the number of states the run used (`--states` overrides the
/// scenario's), so that the table regenerates from its own header.
pub fn to_lut(scn: &Scenario, out: &ShardOutput) -> anyhow::Result<Lut> {
    let mut made = scn.clone();
    made.lut.states = out.states.len();
    let header = LutHeader {
        n_radii: scn.n_radii,
        grid: ActionGrid {
            heights_m: scn.lut.heights_m.clone(),
            angles_deg: scn.lut.angles_deg.clone(),
        },
        sim_params: made.to_toml(),
    };
    let mut b = LutBuilder::new(header).context("LUT header")?;
    for s in &out.states {
        b.add_state(s).context("LUT state")?;
    }
    for e in &out.entries {
        b.add_transition(e.state, e.action, &e.result)
            .with_context(|| format!("transition (state {}, action {})", e.state, e.action))?;
    }
    Ok(b.build())
}

fn load_scenario(path: &Option<PathBuf>) -> anyhow::Result<Scenario> {
    Ok(match path {
        Some(p) => Scenario::from_file(p)?,
        // The chapter's dough at its resolution, with the pressure solve that passes
        // `lutgen validate` (tools/scenarios/chapter.toml is the same as a file).
        None => {
            let d = Scenario::default();
            Scenario {
                solver: d.solver.with_coupling(),
                ..d
            }
        }
    })
}

fn generate(a: GenArgs) -> anyhow::Result<()> {
    let scn = load_scenario(&a.scenario)?;
    let spec = ShardSpec {
        shards: a.shards,
        shard: a.shard,
    };
    spec.validate()?;
    let n_states = a.states.unwrap_or(scn.lut.states);
    if n_states == 0 {
        bail!("--states must be >= 1");
    }
    let ck = a
        .checkpoint
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("{}.ckpt", a.out.display())));
    let t0 = Instant::now();
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:12} [{elapsed_precise}] {bar:30} {pos}/{len} transitions, {per_sec}, ETA {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    // indicatif draws nothing when stderr is not a terminal (batch logs): print a plain line
    // with the rate and ETA instead ([`dough_sim::lutgen::ProgressLog`] says when).
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut phase = true;
    // A plain line every few passes or every minute, whichever first: a tenth of a shard at the
    // shipped resolution is hours.
    let mut log = dough_sim::lutgen::ProgressLog::new(std::time::Instant::now());
    // Transitions simulated when the shard phase began, and when: the rate counts only what this
    // run simulates (indicatif's, and `done`, count the jump over a checkpoint's entries).
    let mut resumed: Option<(usize, std::time::Instant)> = None;
    let base = match &a.extend {
        Some(p) => {
            let what = || format!("--extend {}", p.display());
            let old = Lut::read(p).with_context(what)?;
            let old_scn =
                Scenario::from_toml_str(&old.header.sim_params, "the table's simulator parameters")
                    .with_context(what)?;
            check_extension(&old_scn, old.states.len(), &scn, n_states).with_context(what)?;
            Some(Base {
                states: old.states.clone(),
                transitions: old
                    .transitions
                    .iter()
                    .map(|t| ((t.state, t.action), t.result.clone()))
                    .collect(),
            })
        }
        None => None,
    };
    let out = run_shard_extending(&scn, spec, n_states, &ck, base.as_ref(), &mut |p| {
        if p.discovering != phase || bar.length() != Some(p.total as u64) {
            phase = p.discovering;
            bar.set_length(p.total as u64);
            bar.reset_eta();
        }
        bar.set_message(if p.discovering {
            "discovering"
        } else {
            "shard"
        });
        bar.set_position(p.done as u64);
        let line_due = !tty && log.due(&p, std::time::Instant::now());
        // Discovery has no known end (the states found decide it): no ETA.
        if line_due && p.discovering {
            eprintln!(
                "lutgen: discovering the states: {} expansion passes simulated, {:.0} s elapsed",
                p.done,
                t0.elapsed().as_secs_f64()
            );
        }
        if !p.discovering && resumed.is_none() {
            resumed = Some((p.simulated, std::time::Instant::now()));
        }
        if line_due && !p.discovering {
            let el = t0.elapsed().as_secs_f64();
            let (sim0, since) = resumed.unwrap_or((p.simulated, std::time::Instant::now()));
            let secs = since.elapsed().as_secs_f64();
            let rate = if secs > 0.0 {
                p.simulated.saturating_sub(sim0) as f64 / secs
            } else {
                0.0
            };
            // Before the first pass is simulated (a resumed run reading its checkpoint) there
            // is no rate to make an ETA of.
            let speed = if rate > 0.0 {
                format!("{rate:.2}/s, ETA {:.0} s", p.to_simulate as f64 / rate)
            } else if p.to_simulate == 0 {
                "nothing left to simulate".to_string()
            } else {
                format!("{} to simulate, no rate yet", p.to_simulate)
            };
            eprintln!(
                "lutgen: shard {}/{}: {}/{} transitions, {:.0} s elapsed, {speed}",
                spec.shard, spec.shards, p.done, p.total, el
            );
        }
    })?;
    bar.finish_and_clear();
    for d in &out.diverged {
        eprintln!(
            "lutgen: warning: transition (state {}, action {}) left out of the table: {}",
            d.state, d.action, d.message
        );
    }
    let lut = to_lut(&scn, &out)?;
    lut.write(&a.out)?;
    if let Some(dir) = &a.figures {
        write_figures(&scn, &out, dir)?;
    }
    let sim_seconds: f64 = out.entries.iter().map(|e| e.wall_seconds).sum();
    crate::outln!(
        "{}",
        serde_json::json!({
            "out": a.out.display().to_string(),
            "checkpoint": ck.display().to_string(),
            "shards": spec.shards,
            "shard": spec.shard,
            "states": lut.states.len(),
            "transitions": lut.transitions.len(),
            "simulated_now": out.simulated,
            "from_extended_table": base.as_ref().map(|b| out
                .entries
                .iter()
                .filter(|e| b.transitions.contains_key(&(e.state, e.action)))
                .count()),
            "diverged": out.diverged.iter().map(|d| [d.state, d.action]).collect::<Vec<_>>(),
            "wall_seconds": t0.elapsed().as_secs_f64(),
            "transition_seconds_sum": sim_seconds,
            "particle_radius": scn.solver.particle_radius,
        })
    )?;
    Ok(())
}

fn write_figures(scn: &Scenario, out: &ShardOutput, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("figures dir {}", dir.display()))?;
    for (s, state) in out.states.iter().enumerate() {
        let start = if s == 0 {
            scn.dough.clone()
        } else {
            dough_sim::scenario::InitialShape::State {
                state: state.clone(),
            }
        };
        let o = dough_sim::transition::simulate_transition(
            scn,
            &start,
            dough_sim::lutgen::action_of(scn, 0),
        )?;
        let f = dir.join(format!("state{s:02}_action00.png"));
        dough_sim::figure::write_transition_figure(&o, &f, 2000.0)?;
        eprintln!("figure {}", f.display());
    }
    Ok(())
}

fn merge(a: MergeArgs) -> anyhow::Result<()> {
    let parts: Vec<Lut> = a
        .shards
        .iter()
        .map(|p| Lut::read(p).with_context(|| format!("shard {}", p.display())))
        .collect::<anyhow::Result<_>>()?;
    let lut = Lut::merge(&parts)?;
    lut.write(&a.out)?;
    crate::outln!(
        "{}",
        serde_json::json!({
            "out": a.out.display().to_string(),
            "parts": parts.len(),
            "states": lut.states.len(),
            "transitions": lut.transitions.len(),
        })
    )?;
    Ok(())
}

/// The `info` JSON of a table.
pub fn info_json(lut: &Lut) -> serde_json::Value {
    let g = &lut.header.grid;
    let n_actions = g.heights_m.len() * g.angles_deg.len();
    let scenario: Option<Scenario> = toml::from_str(&lut.header.sim_params).ok();
    let thickness: Vec<f64> = lut.states.iter().map(|s| s.thickness).collect();
    // (state, action) pairs without a transition: passes that diverged in generation, or a
    // shard's share of another shard's.
    let have: std::collections::BTreeSet<(usize, usize)> = lut
        .transitions
        .iter()
        .map(|t| (t.state, t.action))
        .collect();
    let missing: Vec<[usize; 2]> = (0..lut.states.len())
        .flat_map(|s| (0..n_actions).map(move |a| (s, a)))
        .filter(|k| !have.contains(k))
        .map(|(s, a)| [s, a])
        .collect();
    serde_json::json!({
        "states": lut.states.len(),
        "actions": n_actions,
        "transitions": lut.transitions.len(),
        "complete": missing.is_empty(),
        "missing": missing,
        "n_radii": lut.header.n_radii,
        "heights_m": g.heights_m,
        "angles_deg": g.angles_deg,
        "state_thickness_m": thickness,
        "particle_radius": scenario.as_ref().map(|s| s.solver.particle_radius),
        "viscosity": scenario.as_ref().map(|s| s.solver.viscosity),
        "density": scenario.as_ref().map(|s| s.solver.density),
        "yield_stress": scenario.as_ref().map(|s| s.solver.yield_stress),
        // Which pressure solve made the table: `lutgen validate --scenario` checks it.
        "stokes_iterations": scenario.as_ref().map(|s| s.solver.stokes_iterations),
        "wall_pressure_factor": scenario.as_ref().map(|s| s.solver.wall_pressure_factor),
        "viscosity_tolerance": scenario.as_ref().map(|s| s.solver.viscosity_tolerance),
        "pin": scenario.as_ref().map(|s| serde_json::to_value(&s.pin).unwrap_or_default()),
        "sim_params": lut.header.sim_params,
    })
}

fn info(a: InfoArgs) -> anyhow::Result<()> {
    let _ = a.json;
    let lut = Lut::read(&a.file)?;
    crate::outln!("{}", info_json(&lut))?;
    Ok(())
}

fn validate(a: ValidateArgs) -> anyhow::Result<()> {
    let _ = a.json;
    let level = if a.coarse { Level::Coarse } else { Level::Fine };
    let names: Vec<String> = if a.cases.is_empty() {
        CASES.iter().map(|s| s.to_string()).collect()
    } else {
        a.cases.clone()
    };
    let mut base = match &a.scenario {
        Some(path) => Scenario::from_file(path)?.solver,
        None => match a.solver {
            SolverChoice::Coupled => SolverParams::coupled(),
            SolverChoice::Split => SolverParams::default(),
        },
    };
    if let Some(k) = a.stokes {
        base.stokes_iterations = k;
    }
    if let Some(f) = a.wall_pressure_factor {
        base.wall_pressure_factor = f;
    }
    base.validate().context("solver settings")?;
    eprintln!(
        "validate: solver with stokes_iterations = {}, wall_pressure_factor = {}, \
         viscosity_tolerance = {:e}",
        base.stokes_iterations, base.wall_pressure_factor, base.viscosity_tolerance
    );
    let mut cases = Vec::new();
    let mut failed = Vec::new();
    for n in &names {
        eprintln!("validate: {n} ...");
        let r = run_case_with(n, level, &base)
            .with_context(|| format!("unknown case `{n}` (cases: {})", CASES.join(", ")))?
            .with_context(|| format!("case {n}"))?;
        eprintln!(
            "validate: {n}: measured {:.6e}, theory {:.6e}, error {:.1} % ({:.0} s)",
            r.measured,
            r.theory,
            100.0 * r.rel_error,
            r.wall_seconds
        );
        if let (Some(peak), Some(colour)) = (r.peak_rel_error, r.colour_rel_error) {
            eprintln!(
                "validate: {n}: largest error during the run {:.1} %, colour-field volume {:+.1} %",
                100.0 * peak,
                100.0 * colour
            );
        }
        if !r.passed {
            failed.push(format!(
                "{n} ({:.1} % > {:.0} %)",
                100.0 * r.rel_error,
                100.0 * r.limit
            ));
        }
        cases.push(r);
    }
    crate::outln!(
        "{}",
        serde_json::json!({
            "cases": cases,
            "level": if a.coarse { "coarse" } else { "fine" },
            "stokes_iterations": base.stokes_iterations,
            "wall_pressure_factor": base.wall_pressure_factor,
            "viscosity_tolerance": base.viscosity_tolerance,
        })
    )?;
    if !failed.is_empty() {
        bail!("validation failed: {}", failed.join(", "));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use hw_config::dough::DoughShape;

    #[test]
    fn the_lut_header_records_the_state_count_the_run_used_not_the_scenarios() {
        // `--states 2` on a scenario of 10: the header says 2, so the table regenerates from it.
        let scn = Scenario::default();
        assert_eq!(scn.lut.states, 10);
        let n = scn.n_radii;
        let out = ShardOutput {
            states: vec![
                DoughShape::ball(300e-6, n),
                DoughShape::ellipse([0.0, 0.0], 0.09, 0.06, 0.0, n, 0.012),
            ],
            entries: Vec::new(),
            diverged: Vec::new(),
            simulated: 0,
        };
        let lut = to_lut(&scn, &out).unwrap();
        let made = Scenario::from_toml_str(&lut.header.sim_params, "header").unwrap();
        assert_eq!(made.lut.states, 2);
        // Everything else is the scenario as given.
        let mut back = made.clone();
        back.lut.states = scn.lut.states;
        assert_eq!(back, scn);
    }
}
