//! `rodyman bench KIND`: latency benchmarks reporting percentiles and the worst case, each with a
//! baseline measured in the same run. Each kind lives in `crate::bench::<kind>`.

const USAGE: &str =
    "usage: rodyman bench clik|loop|ipc|sph|perception|planner|all [--json] [ARGS...]

kinds:
  clik        one bimanual CLIK step, FK+Jacobian against the `k` crate, allocations per step
  loop        the 1 kHz loop on the in-process CANopen rig against an empty loop
  ipc         iceoryx2 publish-to-receive latency against a Unix-domain socket
  sph         SPH simulator: seconds per transition, particle-steps per second
  perception  one 1280x960 simulated tilted frame to a dough state [--frames N]
  planner     greedy decision and beam plan on the shipped LUT [--target SPEC]
  all         every kind as a subprocess, one table and one JSON [--quick] [--out DIR]

`rodyman bench KIND --help` tells more.";

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let Some(kind) = args.first() else {
        anyhow::bail!("no benchmark kind given: rodyman bench clik|loop|ipc|sph|perception|planner|all (see --help)");
    };
    let rest = &args[1..];
    match kind.as_str() {
        "clik" => crate::bench::clik::run(rest),
        "loop" => crate::bench::rt_loop::run(rest),
        "ipc" => crate::bench::ipc::run(rest),
        "all" => crate::bench::all::run(rest),
        "sph" => crate::bench::sph::run(rest),
        "perception" => crate::bench::perception::run(rest),
        "planner" => crate::bench::planner::run(rest),
        "-h" | "--help" => {
            crate::outln!("{USAGE}")?;
            Ok(())
        }
        other => anyhow::bail!(
            "unknown benchmark `{other}`; expected clik, loop, ipc, sph, perception, planner or all"
        ),
    }
}
