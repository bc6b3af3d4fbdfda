//! The `planner` process (DESIGN.md section 1): DoughState and RobotState in, ToolPath and
//! PlanStatus out, over iceoryx2. The loop is `planner::process::run`; this is its command line.

use std::path::PathBuf;

use clap::Parser;
use planner::process::{run, ProcessOptions};

#[derive(Parser, Debug)]
#[command(about = "RoDyMan dough planner process")]
struct Args {
    /// LUT file.
    #[arg(long)]
    lut: PathBuf,
    /// Target: STATE.json, circle:D or ellipse:LxW@DEG.
    #[arg(long)]
    target: String,
    /// Hardware map (TOML); default: the embedded RoDyMan map.
    #[arg(long)]
    map: Option<PathBuf>,
    /// Planner settings (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Most actions to execute.
    #[arg(long, default_value_t = 12)]
    max_actions: usize,
    /// greedy or beam.
    #[arg(long, default_value = "beam")]
    search: String,
    /// ToolPath look-ahead over rt_control's consumption, milliseconds.
    #[arg(long, default_value_t = 500)]
    lookahead_ms: u64,
    /// Give up when no valid observation or robot state arrives for this long, seconds.
    #[arg(long, default_value_t = 60.0)]
    timeout_s: f64,
    /// Write each executed decision's score table (Fig. 9.16) here as decision_NN.json.
    #[arg(long)]
    log_dir: Option<PathBuf>,
    /// Prefix of every service name (tests and side-by-side runs; empty in production).
    #[arg(long, default_value = "")]
    service_prefix: String,
}

fn main() {
    let a = hw_config::cli::parse_or_exit::<Args>("planner");
    let beam = match a.search.as_str() {
        "greedy" => false,
        "beam" => true,
        other => {
            // Exit 1 like every other bad input of this process (2 is clap's, for a malformed
            // command line).
            eprintln!("planner: unknown search `{other}`: expected greedy or beam");
            std::process::exit(1);
        }
    };
    let opts = ProcessOptions {
        lut: a.lut,
        target: a.target,
        map: a.map,
        config: a.config,
        max_actions: a.max_actions,
        beam,
        lookahead_ms: a.lookahead_ms,
        timeout_s: a.timeout_s,
        node_name: "planner".into(),
        service_prefix: a.service_prefix,
        log_dir: a.log_dir,
    };
    match run(&opts) {
        Ok(o) => println!(
            "{{\"actions\": {}, \"replans\": {}, \"cost\": {}, \"iou\": {}}}",
            o.actions, o.replans, o.cost, o.iou
        ),
        Err(e) => {
            eprintln!("planner: {e:#}");
            std::process::exit(1);
        }
    }
}
