//! Runs one LUT shard with the library generator (the same code `rodyman lutgen` runs), writing
//! only the checkpoint: `lutgen_shard SCENARIO.toml CHECKPOINT SHARDS SHARD STATES`.
//! `rodyman lutgen --scenario ... --shards N --shard I` on the same checkpoint then finds every
//! transition done and writes the LUT file.

use std::path::Path;

use dough_sim::lutgen::{run_shard, ShardSpec};
use dough_sim::scenario::Scenario;

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() != 5 {
        eprintln!("usage: lutgen_shard SCENARIO.toml CHECKPOINT SHARDS SHARD STATES");
        std::process::exit(2);
    }
    let scn = Scenario::from_file(Path::new(&a[0])).unwrap_or_else(|e| {
        eprintln!("lutgen_shard: {e}");
        std::process::exit(1)
    });
    let spec = ShardSpec {
        shards: a[2].parse().unwrap_or(0),
        shard: a[3].parse().unwrap_or(usize::MAX),
    };
    let states: usize = a[4].parse().unwrap_or(0);
    let t0 = std::time::Instant::now();
    let out = run_shard(&scn, spec, states, Path::new(&a[1]), &mut |p| {
        eprintln!(
            "[{:.0} s] {} {}/{}",
            t0.elapsed().as_secs_f64(),
            if p.discovering {
                "discovering"
            } else {
                "transitions"
            },
            p.done,
            p.total
        )
    })
    .unwrap_or_else(|e| {
        eprintln!("lutgen_shard: {e}");
        std::process::exit(1)
    });
    eprintln!(
        "done: {} states, {} transitions ({} simulated) in {:.0} s",
        out.states.len(),
        out.entries.len(),
        out.simulated,
        t0.elapsed().as_secs_f64()
    );
}
