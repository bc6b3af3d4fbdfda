//! Subcommand dispatch of `rodyman`. Each subcommand lives in its own module under `cmd/` and
//! parses its own arguments, so that they evolve independently.

use crate::cmd;

const USAGE: &str = "usage: rodyman SUBCOMMAND [ARGS...]

subcommands:
  kin        forward kinematics and Jacobian of a chain of a URDF
  hwmap      validate a hardware map and print each bus's load
  perceive   dough state from a camera image (and depth)
  plan       action sequence from a LUT to a target
  stretch    closed loop of planner and SPH dough plant, with figures
  lutgen     SPH dough simulator: LUT generation, shards, merge, validation, info
  drives     CiA 402 drive emulator for every drive of the hardware map
  hil        run a command where the map's CAN interfaces exist as vcan
  demo       the whole multi-process stack in simulation, with a report
  plant      the simulated dough, plate and head camera (started by demo)
  bench      latency benchmarks
  can-up     bring the hardware map's CAN buses up (bitrate, FD, txqueuelen)
  up         the stack on the robot (--hardware): real camera and CAN, no plant or emulator
  check-system  what this machine offers against what the stack needs (RT, memlock, shm, CAN, camera)

`rodyman SUBCOMMAND --help` tells more.";

/// Runs `rodyman` with `args` (without the program name); returns the exit code.
pub fn main(args: &[String]) -> i32 {
    let Some(sub) = args.first() else {
        eprintln!("{USAGE}");
        return 2;
    };
    let rest = &args[1..];
    let result = match sub.as_str() {
        "kin" => cmd::kin::run(rest),
        "hwmap" => cmd::hwmap::run(rest),
        "perceive" => cmd::perceive::run(rest),
        "plan" => cmd::plan::run(rest),
        "stretch" => cmd::stretch::run(rest),
        "lutgen" => cmd::lutgen::run(rest),
        "drives" => cmd::drives::run(rest),
        "hil" => cmd::hil::run(rest),
        "demo" => cmd::demo::run(rest),
        "plant" => cmd::plant::run(rest),
        "bench" => cmd::bench::run(rest),
        "check-system" => cmd::check_system::run(rest),
        "can-up" => cmd::can_up::run(rest),
        "up" => cmd::up::run(rest),
        "-h" | "--help" | "help" => {
            // Nothing is left to report if even the usage cannot be written.
            let _ = crate::outln!("{USAGE}");
            return 0;
        }
        other => {
            eprintln!("rodyman: unknown subcommand `{other}`\n{USAGE}");
            return 2;
        }
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("{}", error_line(sub, &e));
            1
        }
    }
}

/// One line: the error and its causes, joined; a cause that the message before it already ends
/// with (an error whose text embeds its source) is said once.
pub(crate) fn error_line(sub: &str, e: &anyhow::Error) -> String {
    let mut line = format!("rodyman {sub}: {e}");
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !line.ends_with(&c) {
            line.push_str(": ");
            line.push_str(&c);
        }
    }
    line
}

/// Writes `text` to stdout, the one way the subcommands print their results (JSON, tables). A
/// reader that has gone away (`rodyman kin ... | head -c 300`) ends the output quietly: the
/// command's work is done and the reader asked for no more, so EPIPE is not an error, and it must
/// not be `println!`'s panic. Other write errors (a full disk behind a redirect) are.
pub fn print_stdout(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(anyhow::Error::new(e).context("cannot write to stdout"))
        }
        _ => Ok(()),
    }
}

/// `seconds` given as `flag` as a [`std::time::Duration`], refused with one line unless it is a
/// positive number a `Duration` can hold: `Duration::from_secs_f64` panics on NaN, on negative
/// values and on anything past about 1.8e19 s (`--timeout 1e300`), so every user-given time goes
/// through here before a process is started or a file written.
pub fn duration_arg(flag: &str, seconds: f64) -> anyhow::Result<std::time::Duration> {
    anyhow::ensure!(
        seconds.is_finite() && seconds > 0.0,
        "{flag} must be a positive number of seconds, got {seconds:?}"
    );
    // `{:?}`: Display would write 1e300 out in 301 digits.
    std::time::Duration::try_from_secs_f64(seconds).map_err(|_| {
        anyhow::anyhow!(
            "{flag} {seconds:?} s is too long: at most about 1.8e19 s can be waited for"
        )
    })
}

/// `println!` through [`print_stdout`]: evaluates to `anyhow::Result<()>`, EPIPE is quiet.
#[macro_export]
macro_rules! outln {
    () => {
        $crate::cli::print_stdout("\n")
    };
    ($($arg:tt)*) => {
        $crate::cli::print_stdout(&format!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` through [`print_stdout`].
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::cli::print_stdout(&format!($($arg)*))
    };
}

/// The calibrated hardware map `install.sh` puts in place (ROBOT.md section 7).
pub const INSTALLED_MAP: &str = "/etc/rodyman/rodyman.toml";
/// The table `install.sh` puts in place (ROBOT.md: a table generated for this robot goes there).
pub const INSTALLED_LUT: &str = "/usr/local/share/rodyman/default.lut";

/// Installed file `path` under the inspected `root`, when it is a file.
pub fn installed(root: &std::path::Path, path: &str) -> Option<std::path::PathBuf> {
    let p = root.join(path.trim_start_matches('/'));
    p.is_file().then_some(p)
}

/// The hardware map of a command that works on the robot itself (`up --hardware`, `can-up`,
/// `check-system`): `--map` when given, else the installed calibration under `root` when there
/// is one, else None (the map built into the binary). Says on stderr which one, as `command`.
pub fn robot_map(
    command: &str,
    explicit: Option<&std::path::Path>,
    root: &std::path::Path,
) -> Option<std::path::PathBuf> {
    let chosen = explicit
        .map(std::path::Path::to_path_buf)
        .or_else(|| installed(root, INSTALLED_MAP));
    match &chosen {
        Some(p) => eprintln!("rodyman {command}: hardware map {}", p.display()),
        None => eprintln!("rodyman {command}: the shipped hardware map (no {INSTALLED_MAP})"),
    }
    chosen
}

/// Parses `args` with clap for subcommand `name` ([`hw_config::cli`]'s convention); `--help`
/// prints and exits 0, a malformed command line is an error of one line.
pub fn parse<P: clap::Parser>(name: &str, args: &[String]) -> anyhow::Result<P> {
    let argv = std::iter::once(format!("rodyman {name}")).chain(args.iter().cloned());
    match hw_config::cli::parse_from(argv) {
        Ok(p) => Ok(p),
        Err(hw_config::cli::NotParsed::Shown(text)) => {
            // Nothing is left to report if even the help cannot be written.
            let _ = crate::out!("{text}");
            std::process::exit(0);
        }
        Err(hw_config::cli::NotParsed::Malformed(line)) => Err(anyhow::anyhow!("{line}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("transition (state 7, action 29): {source}")]
    struct Embeds {
        source: std::io::Error,
    }

    #[test]
    fn a_time_flag_a_duration_cannot_hold_is_refused_naming_the_flag() {
        assert_eq!(
            duration_arg("--timeout", 1.5).unwrap(),
            std::time::Duration::from_millis(1500)
        );
        for bad in [1e300, f64::INFINITY, f64::NAN, -1.0, 0.0] {
            let e = duration_arg("--timeout", bad).unwrap_err().to_string();
            assert!(
                e.starts_with("--timeout") && !e.contains('\n'),
                "{bad}: {e}"
            );
        }
    }

    #[derive(clap::Parser, Debug)]
    struct Numbers {
        #[arg(long)]
        count: Option<usize>,
        #[arg(long)]
        offset: Option<f64>,
    }

    #[test]
    fn a_negative_number_is_a_value_refused_by_its_flag_or_taken_by_one_that_accepts_it() {
        let args = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let e = parse::<Numbers>("t", &args(&["--count", "-1"]))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("invalid value '-1' for '--count <COUNT>'"),
            "{e}"
        );
        let n = parse::<Numbers>("t", &args(&["--offset", "-0.25"])).unwrap();
        assert_eq!(n.offset, Some(-0.25));
        // A word that is no number is still an unknown flag.
        let e = parse::<Numbers>("t", &args(&["--bogus"]))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("unexpected argument '--bogus'"), "{e}");
    }

    #[test]
    fn an_error_line_says_each_cause_once() {
        let io = || std::io::Error::other("the pass diverged");
        // The source embedded in the message is not repeated.
        let e = anyhow::Error::new(Embeds { source: io() });
        assert_eq!(
            error_line("lutgen", &e),
            "rodyman lutgen: transition (state 7, action 29): the pass diverged"
        );
        // A context's cause, not in its message, is added.
        let e = anyhow::Error::new(io()).context("shard 3");
        assert_eq!(
            error_line("lutgen", &e),
            "rodyman lutgen: shard 3: the pass diverged"
        );
    }
}
