//! `cargo xtask`: the project's one entry point for machine set-up, every check, the tests and
//! the demo. It has no dependencies so that it builds on a fresh machine before anything else is
//! installed; everything it does is printed before it is done.
//!
//! - `cargo xtask setup`: installs what the stack needs, idempotently (Debian packages, PyPI tools).
//! - `cargo xtask test`: set-up, then fmt, clippy `-D warnings`, rustdoc, the whole test suite
//!   (including the HIL tests on vcan inside a VM), and a short demo whose summary is checked.
//! - `cargo xtask demo [ARGS]`: set-up, release build, then `rodyman demo` on the defaults (or ARGS).
//! - `cargo xtask check`: fmt, clippy and rustdoc only.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Instant;

/// Debian packages: OpenCV with contrib (aruco) and clang for the `opencv` crate's bindings,
/// qemu + a stock kernel for the CAN VM, can-utils for the external bus peer, fonts for figures.
const APT_PACKAGES: &[&str] = &[
    "libopencv-dev",
    "libopencv-contrib-dev",
    "clang",
    "libclang-dev",
    "qemu-system-x86",
    "linux-image-amd64",
    "can-utils",
    // virtme-ng needs a static busybox for the VM's init (rodyman hil).
    "busybox-static",
    "iproute2",
    "kmod",
    "fonts-dejavu-core",
];

/// PyPI tools: virtme-ng boots the VM, cantools decodes candump logs with our DBC.
const PIP_PACKAGES: &[(&str, &str)] = &[("virtme-ng", "vng"), ("cantools", "cantools")];

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = workspace_root();
    std::env::set_current_dir(&root).expect("workspace root exists");
    let result = match args.first().map(String::as_str) {
        Some("setup") => setup(),
        Some("test") => setup().and_then(|_| test()),
        Some("check") => setup().and_then(|_| check()),
        Some("demo") => setup().and_then(|_| demo(&args[1..])),
        _ => {
            eprintln!(
                "usage: cargo xtask setup|test|check|demo [ARGS]\n\n\
                 setup  install what the stack needs on this machine (idempotent)\n\
                 test   setup + fmt + clippy + rustdoc + all tests (incl. HIL in a VM) + short demo\n\
                 check  setup + fmt + clippy + rustdoc\n\
                 demo   setup + release build + `rodyman demo` (ARGS passed through)"
            );
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}

fn workspace_root() -> PathBuf {
    // tools/xtask -> workspace root. `cargo run` sets CARGO_MANIFEST_DIR for the process too, and
    // that one is the checkout being worked on: the compile-time value is where the binary was
    // built, and cargo keeps a target directory copied from another checkout fresh (its
    // fingerprints are relative), so a CI clone with a copied target checked the other tree.
    let manifest_dir = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    manifest_dir
        .ancestors()
        .nth(2)
        .expect("xtask lives two levels below the root")
        .to_path_buf()
}

fn step(title: &str) {
    eprintln!("\n==> {title}");
}

fn run(cmd: &mut Command) -> Result<(), String> {
    eprintln!("    $ {}", show(cmd));
    let t = Instant::now();
    let status = cmd
        .status()
        .map_err(|e| format!("could not start `{}`: {e}", show(cmd)))?;
    if status.success() {
        eprintln!("    ({:.1} s)", t.elapsed().as_secs_f64());
        Ok(())
    } else {
        Err(format!("`{}` failed with {status}", show(cmd)))
    }
}

fn show(cmd: &Command) -> String {
    let mut s = cmd.get_program().to_string_lossy().into_owned();
    for a in cmd.get_args() {
        s.push(' ');
        s.push_str(&a.to_string_lossy());
    }
    s
}

fn have(program: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(format!("command -v {program} >/dev/null 2>&1"))
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

fn dpkg_installed(pkg: &str) -> bool {
    Command::new("dpkg-query")
        .args(["-W", "-f=${Status}", pkg])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).contains("install ok installed"))
        .unwrap_or(false)
}

fn setup() -> Result<(), String> {
    step(
        "set-up: Debian packages (OpenCV + contrib, clang, qemu, kernel for the CAN VM, can-utils)",
    );
    let missing: Vec<&str> = APT_PACKAGES
        .iter()
        .copied()
        .filter(|p| !dpkg_installed(p))
        .collect();
    if missing.is_empty() {
        eprintln!("    all present");
    } else {
        eprintln!("    missing: {}", missing.join(" "));
        let sudo = if is_root() { vec![] } else { vec!["sudo"] };
        let apt = |args: &[&str]| {
            let mut c = Command::new(if sudo.is_empty() { "apt-get" } else { "sudo" });
            if !sudo.is_empty() {
                c.arg("apt-get");
            }
            c.args(args).env("DEBIAN_FRONTEND", "noninteractive");
            c
        };
        run(apt(&["update", "-qq"]).arg("-o").arg("Dpkg::Use-Pty=0"))?;
        let mut install = apt(&["install", "-y", "-qq", "--no-install-recommends"]);
        install.args(&missing);
        run(&mut install)?;
    }
    step("set-up: PyPI tools (virtme-ng for the VM, cantools for the bus peer)");
    for (pkg, program) in PIP_PACKAGES {
        if have(program) {
            eprintln!("    {pkg}: present");
        } else {
            run(Command::new("python3").args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
                pkg,
            ]))?;
            // pyenv installs console scripts behind shims that need a rehash.
            if have("pyenv") {
                let _ = Command::new("pyenv").arg("rehash").status();
            }
        }
    }
    Ok(())
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

fn check() -> Result<(), String> {
    step("format");
    run(cargo().args(["fmt", "--all", "--check"]))?;
    step("clippy, warnings are errors");
    run(cargo().args([
        "clippy",
        "--release",
        "--workspace",
        "--all-targets",
        "--",
        "-D",
        "warnings",
    ]))?;
    step("rustdoc, warnings are errors");
    run(cargo()
        .args(["doc", "--release", "--workspace", "--no-deps"])
        .env("RUSTDOCFLAGS", "-D warnings"))?;
    Ok(())
}

fn test() -> Result<(), String> {
    let t = Instant::now();
    check()?;
    step("build (release: tests, benchmarks and the demo share one build)");
    run(cargo().args(["build", "--release", "--workspace", "--bins"]))?;
    step("tests: unit, integration, cross-process and HIL (vcan in a VM where the kernel has no CAN)");
    // Set-up installed the VM: the HIL tests must run, not pass skipped (tests::REQUIRE_HIL).
    run(cargo()
        .args(["test", "--release", "--workspace", "--no-fail-fast"])
        .env("RODYMAN_REQUIRE_HIL", "1"))?;
    step("short demo: the whole stack in simulation with a reduced action budget");
    let short_demo = |out: &Path| {
        let _ = std::fs::remove_dir_all(out);
        run(Command::new("target/release/rodyman").args([
            "demo",
            "--max-actions",
            "3",
            "--check",
            "--out",
            &out.to_string_lossy(),
        ]))
    };
    let first = Path::new("target/ci-demo");
    if let Err(e) = short_demo(first) {
        // A host stall of tens of milliseconds (this VM is a guest; the demo measured one such
        // stall in about 12 runs) stops rt_control with an Overrun fault, as it must: it is
        // not the stack failing but the machine. That one outcome gets one more run, and
        // both runs are reported; every other failure, or the same fault twice, fails.
        if !ended_in_overrun_fault(first) {
            return Err(e);
        }
        eprintln!(
            "\nshort demo: rt_control stopped on an Overrun fault (consecutive missed cycles: a \
             host stall), see {}/summary.json and {}/logs; running it once more",
            first.display(),
            first.display()
        );
        short_demo(Path::new("target/ci-demo-rerun"))?;
    }
    eprintln!("\nall checks passed in {:.0} s", t.elapsed().as_secs_f64());
    Ok(())
}

/// Whether the demo in `out` ended because rt_control faulted on consecutive overruns
/// (its summary's `outcome`; xtask has no JSON parser, and the value is one fixed string).
fn ended_in_overrun_fault(out: &Path) -> bool {
    std::fs::read_to_string(out.join("summary.json"))
        .map(|s| s.contains("\"outcome\": \"rt_control fault Overrun\""))
        .unwrap_or(false)
}

fn demo(args: &[String]) -> Result<(), String> {
    step("release build");
    run(cargo().args(["build", "--release", "--workspace", "--bins"]))?;
    step("rodyman demo: plant + simulated camera, perception, planner, rt_control, drive emulator");
    let mut cmd = Command::new("target/release/rodyman");
    cmd.arg("demo");
    if args.is_empty() {
        cmd.args(["--out", "out/demo"]);
    } else {
        cmd.args(args);
    }
    run(&mut cmd)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The summary as `rodyman demo` writes it (serde_json, pretty), with `outcome`.
    fn summary_dir(name: &str, outcome: Option<&str>) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("xtask-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        if let Some(o) = outcome {
            std::fs::write(
                d.join("summary.json"),
                format!("{{\n  \"final_cost\": 0.13,\n  \"outcome\": \"{o}\",\n  \"reached\": false\n}}"),
            )
            .unwrap();
        }
        d
    }

    #[test]
    fn only_an_overrun_fault_earns_the_short_demo_a_second_run() {
        for (name, outcome, rerun) in [
            ("overrun", Some("rt_control fault Overrun"), true),
            ("timeout", Some("rt_control fault FeedbackTimeout"), false),
            (
                "gave-up",
                Some("planner stopped short of the target"),
                false,
            ),
            ("no-summary", None, false),
        ] {
            let d = summary_dir(name, outcome);
            assert_eq!(ended_in_overrun_fault(&d), rerun, "{name}");
            let _ = std::fs::remove_dir_all(&d);
        }
    }
}
