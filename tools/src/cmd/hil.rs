//! `rodyman hil [--map FILE] [--rwdir DIR]... -- CMD ARGS...`: runs CMD where the hardware map's
//! CAN interfaces exist as vcan (DESIGN.md section 5).
//!
//! * Natively when this kernel can create vcan interfaces (`modprobe vcan`, then a probe
//!   `ip link add ... type vcan`): one vcan per bus of the map, named by the map's `interface`,
//!   MTU 72 on FD buses and 16 on classical ones, `txqueuelen` 1000, up; CMD runs; the
//!   interfaces this command created are deleted afterwards.
//! * Otherwise inside a VM: `vng --disable-kvm` (virtme-ng + qemu TCG + the newest
//!   `/boot/vmlinuz-*` whose modules have vcan), which boots in tens of seconds and sees this
//!   machine's file system read-only (the working directory included). Inside, the same
//!   `rodyman hil` loads `vcan` and `can-raw`, creates the interfaces and runs CMD. `--rwdir`
//!   directories are writable in the VM and their contents come back; `/tmp` elsewhere is a
//!   throw-away overlay.
//!
//! CMD sees `RODYMAN_HIL_MODE=native` or `RODYMAN_HIL_MODE=vm` (timings inside the VM are
//! inflated by emulation: use it for function, measure latency natively). The exit code is CMD's.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hw_config::map::HardwareMap;

#[derive(clap::Parser, Debug)]
#[command(
    about = "Run a command where the map's CAN interfaces exist as vcan (natively or in a VM)"
)]
struct Args {
    /// Hardware map (default: the shipped map).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Directory writable inside the VM (results come back through it); repeatable.
    #[arg(long = "rwdir")]
    rwdirs: Vec<PathBuf>,
    /// VM memory.
    #[arg(long, default_value = "1G")]
    memory: String,
    /// Use the VM even where the kernel has vcan.
    #[arg(long)]
    force_vm: bool,
    /// Seconds a VM run may take (boot, set-up and CMD) before it is killed.
    #[arg(long, default_value_t = 300.0)]
    vm_timeout: f64,
    /// Times a VM run that exceeded --vm-timeout is started again (an emulated boot without KVM
    /// occasionally hangs before it runs anything).
    #[arg(long, default_value_t = 1)]
    vm_retries: u32,
    /// Print `native` or `vm` (how CMD would run) and exit; exit code 1 with the reason on
    /// stderr when neither is possible.
    #[arg(long)]
    probe: bool,
    /// The command and its arguments (after `--`).
    #[arg(last = true)]
    command: Vec<String>,
}

const IN_VM_ENV: &str = "RODYMAN_HIL_IN_VM";

fn quiet(cmd: &mut Command) -> bool {
    cmd.stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn ip(args: &[&str]) -> Result<()> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .context("cannot run `ip` (iproute2)")?;
    if !out.status.success() {
        bail!(
            "`ip {}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(())
}

/// Whether this kernel can create vcan interfaces (loads the modules if it can).
fn native_vcan_available() -> bool {
    let _ = quiet(Command::new("modprobe").arg("vcan"));
    let _ = quiet(Command::new("modprobe").arg("can-raw"));
    let probe = format!("rdmprobe{}", std::process::id() % 10_000);
    if quiet(Command::new("ip").args(["link", "add", "dev", &probe, "type", "vcan"])) {
        let _ = quiet(Command::new("ip").args(["link", "delete", "dev", &probe]));
        true
    } else {
        false
    }
}

fn interface_exists(name: &str) -> bool {
    quiet(Command::new("ip").args(["link", "show", "dev", name]))
}

/// Creates the map's interfaces that do not exist yet; returns the ones created.
fn create_interfaces(map: &HardwareMap) -> Result<Vec<String>> {
    let mut created = Vec::new();
    for b in &map.buses {
        if interface_exists(&b.interface) {
            eprintln!(
                "rodyman hil: {} exists already, using it as it is",
                b.interface
            );
            continue;
        }
        // The `ip` commands of `rodyman can-up --vcan` (the MTU of the bus's frame format, a
        // long queue, up); the module is loaded already (`native_vcan_available`, or the VM).
        let spec = super::can_up::BusSpec::from(b);
        for c in super::can_up::commands(&spec, true, 1000)? {
            if c[0] == "ip" {
                let args: Vec<&str> = c[1..].iter().map(String::as_str).collect();
                ip(&args)?;
                if c.get(2).map(String::as_str) == Some("add") {
                    created.push(b.interface.clone());
                }
            }
        }
    }
    Ok(created)
}

fn exit_code(status: std::process::ExitStatus) -> i32 {
    use std::os::unix::process::ExitStatusExt;
    status
        .code()
        .unwrap_or_else(|| 128 + status.signal().unwrap_or(0))
}

fn run_here(map: &HardwareMap, command: &[String], mode: &str) -> Result<i32> {
    let created = create_interfaces(map)?;
    let names: Vec<&str> = map.buses.iter().map(|b| b.interface.as_str()).collect();
    eprintln!(
        "rodyman hil: vcan {} up; running `{}` ({mode})",
        names.join(" "),
        command.join(" ")
    );
    let status = Command::new(&command[0])
        .args(&command[1..])
        .env("RODYMAN_HIL_MODE", mode)
        .status()
        .with_context(|| format!("cannot run `{}`", command[0]));
    for name in &created {
        let _ = quiet(Command::new("ip").args(["link", "delete", "dev", name]));
    }
    Ok(exit_code(status?))
}

fn find_in_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    let mut dirs: Vec<PathBuf> = std::env::split_paths(&path).collect();
    if let Some(home) = std::env::var_os("HOME") {
        dirs.push(Path::new(&home).join(".local/bin"));
    }
    dirs.into_iter().map(|d| d.join(name)).find(|p| p.is_file())
}

/// The newest `/boot/vmlinuz-*` whose modules include vcan.
fn find_kernel() -> Option<(PathBuf, String)> {
    let mut found: Vec<(PathBuf, String)> = std::fs::read_dir("/boot")
        .ok()?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let version = name.strip_prefix("vmlinuz-")?.to_owned();
            let can_dir = Path::new("/lib/modules")
                .join(&version)
                .join("kernel/drivers/net/can");
            let has_vcan = std::fs::read_dir(&can_dir)
                .ok()?
                .filter_map(|e| e.ok())
                .any(|e| e.file_name().to_string_lossy().starts_with("vcan.ko"));
            has_vcan.then(|| (e.path(), version))
        })
        .collect();
    found.sort_by(|a, b| a.1.cmp(&b.1));
    found.pop()
}

/// Why the VM cannot run here, or the pieces to run it.
fn vm_tools() -> Result<(PathBuf, PathBuf, String)> {
    let vng = find_in_path("vng").ok_or_else(|| {
        anyhow::anyhow!("no vcan in this kernel and `vng` not found (pip install virtme-ng)")
    })?;
    if find_in_path("qemu-system-x86_64").is_none() {
        bail!("no vcan in this kernel and qemu-system-x86_64 not found (apt-get install qemu-system-x86)");
    }
    let (kernel, version) = find_kernel()
        .ok_or_else(|| anyhow::anyhow!("no vcan in this kernel and no /boot/vmlinuz-* with vcan modules (apt-get install linux-image-amd64)"))?;
    Ok((vng, kernel, version))
}

/// Whether `rodyman hil` can run anything on this machine: native vcan, or the VM's tools.
/// Tests use it to skip (with the reason) only where neither exists.
pub fn availability() -> std::result::Result<&'static str, String> {
    if native_vcan_available() {
        return Ok("native");
    }
    vm_tools().map(|_| "vm").map_err(|e| e.to_string())
}

fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        s.to_owned()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

fn run_in_vm(a: &Args) -> Result<i32> {
    let (vng, kernel, version) = vm_tools()?;
    let exe = std::env::current_exe().context("cannot find the rodyman executable")?;
    let mut inner = vec![
        format!("{IN_VM_ENV}=1"),
        exe.to_string_lossy().into_owned(),
        "hil".into(),
    ];
    if let Some(m) = &a.map {
        let abs =
            std::fs::canonicalize(m).with_context(|| format!("cannot find map {}", m.display()))?;
        inner.push("--map".into());
        inner.push(abs.to_string_lossy().into_owned());
    }
    inner.push("--".into());
    inner.extend(a.command.iter().cloned());
    let script = format!(
        "env {}",
        inner
            .iter()
            .map(|s| shell_quote(s))
            .collect::<Vec<_>>()
            .join(" ")
    );
    eprintln!(
        "rodyman hil: this kernel has no vcan; running in an emulated VM (virtme-ng, qemu without KVM, kernel {version}): timings inside are inflated"
    );
    let mut cmd = Command::new(&vng);
    cmd.arg("--disable-kvm")
        .arg("--run")
        .arg(&kernel)
        .arg("--memory")
        .arg(&a.memory)
        .arg("--cpus")
        .arg("2");
    for d in &a.rwdirs {
        let abs = std::fs::canonicalize(d)
            .with_context(|| format!("--rwdir {}: no such directory", d.display()))?;
        cmd.arg("--rwdir").arg(abs);
    }
    // The VM's output is copied through pipes rather than inherited: given the caller's stdout
    // file itself, the VM's console rewrote it from offset 0 (a `cargo test > log` lost its log).
    cmd.arg("--exec")
        .arg(&script)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // Its own process group, so that a hung VM (vng, virtme-run, qemu) is killed as a whole.
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    let t0 = Instant::now();
    let mut attempt = 0u32;
    let status = loop {
        attempt += 1;
        let mut child = cmd
            .spawn()
            .with_context(|| format!("cannot run {}", vng.display()))?;
        let forward_out = child
            .stdout
            .take()
            .map(|mut o| std::thread::spawn(move || std::io::copy(&mut o, &mut std::io::stdout())));
        let forward_err = child
            .stderr
            .take()
            .map(|mut e| std::thread::spawn(move || std::io::copy(&mut e, &mut std::io::stderr())));
        let started = Instant::now();
        let finished = loop {
            if let Some(st) = child
                .try_wait()
                .with_context(|| format!("waiting for {}", vng.display()))?
            {
                break Some(st);
            }
            if started.elapsed().as_secs_f64() > a.vm_timeout {
                // SAFETY: kill(2) of the process group we created for this child.
                unsafe { libc::kill(-(child.id() as libc::pid_t), libc::SIGKILL) };
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        for t in [forward_out, forward_err].into_iter().flatten() {
            let _ = t.join();
        }
        match finished {
            Some(st) => break st,
            None if attempt <= a.vm_retries => eprintln!(
                "rodyman hil: the VM run exceeded {:.0} s and was killed; starting it again ({} of {})",
                a.vm_timeout, attempt, a.vm_retries
            ),
            None => bail!(
                "the VM run exceeded {:.0} s {} time(s) and was killed (raise --vm-timeout if CMD needs longer)",
                a.vm_timeout,
                attempt
            ),
        }
    };
    let code = exit_code(status);
    eprintln!(
        "rodyman hil: VM run took {:.1} s (boot, set-up and command), exit code {code}",
        t0.elapsed().as_secs_f64()
    );
    Ok(code)
}

/// Entry point.
pub fn run(args: &[String]) -> Result<()> {
    let a: Args = crate::cli::parse("hil", args)?;
    anyhow::ensure!(
        a.vm_timeout.is_finite() && a.vm_timeout > 0.0,
        "--vm-timeout must be positive seconds, got {}",
        a.vm_timeout
    );
    if a.probe {
        match availability() {
            Ok(mode) => {
                crate::outln!("{mode}")?;
                return Ok(());
            }
            Err(why) => bail!("{why}"),
        }
    }
    if a.command.is_empty() {
        bail!("no command given: rodyman hil [OPTIONS] -- CMD ARGS...");
    }
    let map = HardwareMap::load_validated(a.map.as_deref())?;
    let code = if std::env::var_os(IN_VM_ENV).is_some() {
        let _ = quiet(Command::new("modprobe").arg("vcan"));
        let _ = quiet(Command::new("modprobe").arg("can-raw"));
        run_here(&map, &a.command, "vm")?
    } else if !a.force_vm && native_vcan_available() {
        eprintln!("rodyman hil: this kernel has vcan; running natively");
        run_here(&map, &a.command, "native")?
    } else {
        run_in_vm(&a)?
    };
    if code != 0 {
        std::process::exit(code);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_quoting_keeps_plain_words_and_wraps_the_rest() {
        assert_eq!(
            shell_quote("target/release/rodyman"),
            "target/release/rodyman"
        );
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }

    #[test]
    fn a_non_positive_vm_timeout_is_refused() {
        let args: Vec<String> = ["--vm-timeout", "0", "--", "true"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let e = run(&args).unwrap_err().to_string();
        assert!(e.contains("--vm-timeout must be positive"), "{e}");
    }

    #[test]
    fn a_missing_command_is_refused() {
        let e = run(&[]).unwrap_err().to_string();
        assert!(e.contains("no command given"), "{e}");
    }
}
