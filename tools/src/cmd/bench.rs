//! `rodyman bench KIND`: latency benchmarks reporting percentiles and the worst case, each with a
//! baseline measured in the same run. Each kind lives in `crate::bench::<kind>`.

const USAGE: &str = "usage: rodyman bench clik|loop|ipc|sph|all [--json] [ARGS...]";

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let Some(kind) = args.first() else {
        anyhow::bail!("{USAGE}");
    };
    let rest = &args[1..];
    match kind.as_str() {
        "clik" => crate::bench::clik::run(rest),
        "loop" => crate::bench::rt_loop::run(rest),
        "ipc" => crate::bench::ipc::run(rest),
        "all" => crate::bench::all::run(rest),
        "sph" => crate::bench::sph::run(rest),
        "-h" | "--help" => {
            println!("{USAGE}");
            Ok(())
        }
        other => anyhow::bail!("unknown benchmark `{other}`; {USAGE}"),
    }
}
