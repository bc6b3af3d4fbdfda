//! `rodyman check-system`: what this machine offers against what the stack needs on the robot's
//! onboard PC (issue 8). Each line is ok / warn / fail with the fix; `--json` for scripts. The
//! exit code is non-zero only when a check fails (a warning still lets the stack run, degraded).

use std::path::Path;

use serde::Serialize;

/// Verdict of one check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    /// Meets the need.
    Ok,
    /// Runs, but worse than it should (e.g. no PREEMPT_RT).
    Warn,
    /// The stack cannot run as configured.
    Fail,
}

/// One line of the report.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// What was checked.
    pub name: String,
    /// Verdict.
    pub level: Level,
    /// What was found.
    pub found: String,
    /// How to fix it (empty when ok).
    pub fix: String,
}

#[derive(clap::Parser, Debug)]
#[command(about = "Report what this machine offers against what the stack needs")]
struct Args {
    /// Hardware map whose CAN buses are checked (default: /etc/rodyman/rodyman.toml when
    /// installed, else the shipped map).
    #[arg(long)]
    map: Option<std::path::PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Camera device expected (V4L2).
    #[arg(long, default_value = "/dev/video0")]
    camera: String,
    /// Minimum /dev/shm size in MiB (RgbdFrame services need ~6 MiB per sample and history).
    #[arg(long, default_value_t = 256)]
    min_shm_mib: u64,
    /// Root of the file system to inspect (tests point this at a fake tree).
    #[arg(long, default_value = "/", hide = true)]
    root: std::path::PathBuf,
}

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a: Args = crate::cli::parse("check-system", args)?;
    let map_path = crate::cli::robot_map("check-system", a.map.as_deref(), &a.root);
    let map = hw_config::map::HardwareMap::load_validated(map_path.as_deref())?;
    let buses: Vec<(String, u32, bool, Option<u32>)> = map
        .buses
        .iter()
        .map(|b| (b.interface.clone(), b.bitrate, b.fd, b.data_bitrate))
        .collect();
    let mut checks = check_all(&a.root, &buses, &a.camera, a.min_shm_mib);
    checks.push(unbound_work_check(&a.root, map.rt.cpu));
    if a.json {
        crate::outln!("{}", serde_json::to_string_pretty(&checks)?)?;
    } else {
        for c in &checks {
            let tag = match c.level {
                Level::Ok => "ok  ",
                Level::Warn => "warn",
                Level::Fail => "FAIL",
            };
            crate::outln!("{tag}  {:<28} {}", c.name, c.found)?;
            if !c.fix.is_empty() {
                crate::outln!("      {:<28} fix: {}", "", c.fix)?;
            }
        }
    }
    let failed = checks.iter().filter(|c| c.level == Level::Fail).count();
    anyhow::ensure!(failed == 0, "{failed} check(s) failed");
    Ok(())
}

fn read(root: &Path, p: &str) -> Option<String> {
    std::fs::read_to_string(root.join(p.trim_start_matches('/'))).ok()
}

fn check(name: &str, level: Level, found: String, fix: &str) -> Check {
    Check {
        name: name.into(),
        level,
        found,
        fix: if level == Level::Ok {
            String::new()
        } else {
            fix.into()
        },
    }
}

/// Whether unbound kernel work (workqueues) may run on the loop's CPU `rt_cpu` (the map's
/// `rt.cpu`): on a kernel without preemption a kworker there holds the loop until it yields
/// (demo::kernel_work). `isolcpus=` excludes the isolated CPUs from the mask at boot.
pub fn unbound_work_check(root: &Path, rt_cpu: Option<usize>) -> Check {
    use crate::demo::kernel_work::{format_cpu_mask, parse_cpu_mask, UNBOUND_CPUMASK};
    let name = "unbound kernel work";
    let text = read(root, UNBOUND_CPUMASK).map(|t| t.trim().to_string());
    let Some(cpus) = text.as_deref().and_then(parse_cpu_mask) else {
        return check(
            name,
            Level::Warn,
            format!(
                "{UNBOUND_CPUMASK}: {}",
                text.as_deref().unwrap_or("not readable")
            ),
            "a kernel with /sys/devices/virtual/workqueue (3.10 and later)",
        );
    };
    let Some(cpu) = rt_cpu else {
        return check(
            name,
            Level::Warn,
            format!("CPUs {cpus:?}; no rt.cpu in the hardware map to keep it off"),
            "set rt.cpu = N in the hardware map (and isolcpus=N at boot)",
        );
    };
    let rest: Vec<usize> = cpus.iter().copied().filter(|&c| c != cpu).collect();
    let fix = match format_cpu_mask(&rest) {
        Ok(mask) => format!(
            "boot with isolcpus={cpu}, or at run time: echo {mask} > {UNBOUND_CPUMASK} \
             (`rodyman demo` does this for its run)"
        ),
        Err(_) => format!("the mask holds only CPU {cpu}: give the kernel another CPU"),
    };
    check(
        name,
        if cpus.contains(&cpu) {
            Level::Warn
        } else {
            Level::Ok
        },
        format!("CPUs {cpus:?} (rt.cpu = {cpu})"),
        &fix,
    )
}

/// Runs every check against the file system under `root` (normally `/`).
pub fn check_all(
    root: &Path,
    buses: &[(String, u32, bool, Option<u32>)],
    camera: &str,
    min_shm_mib: u64,
) -> Vec<Check> {
    let mut out = Vec::new();

    // PREEMPT_RT: /sys/kernel/realtime is 1 on an RT kernel; the version string says PREEMPT_RT.
    let rt_flag = read(root, "/sys/kernel/realtime").map(|s| s.trim() == "1");
    let version = read(root, "/proc/version").unwrap_or_default();
    let is_rt = rt_flag.unwrap_or(false) || version.contains("PREEMPT_RT");
    out.push(check(
        "kernel PREEMPT_RT",
        if is_rt { Level::Ok } else { Level::Warn },
        version
            .split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" "),
        "install a PREEMPT_RT kernel (Debian: linux-image-rt-amd64) for bounded 1 kHz latency",
    ));

    // Isolated cores for rt_control.
    let cmdline = read(root, "/proc/cmdline").unwrap_or_default();
    let isolated = read(root, "/sys/devices/system/cpu/isolated")
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    let iso = cmdline
        .split_whitespace()
        .find(|w| w.starts_with("isolcpus="))
        .map(str::to_string)
        .or_else(|| (!isolated.is_empty()).then(|| format!("isolated={isolated}")));
    out.push(check(
        "isolated CPU for rt_control",
        if iso.is_some() {
            Level::Ok
        } else {
            Level::Warn
        },
        iso.unwrap_or_else(|| "none".into()),
        "boot with isolcpus=N nohz_full=N rcu_nocbs=N and set rt.cpu = N in the hardware map",
    ));

    // RT priority and memlock limits of this process (systemd units set LimitRTPRIO/MEMLOCK).
    let (rtprio, memlock) = limits();
    out.push(check(
        "RLIMIT_RTPRIO",
        if rtprio >= 80 { Level::Ok } else { Level::Warn },
        if rtprio == u64::MAX {
            "unlimited".into()
        } else {
            rtprio.to_string()
        },
        "run as root or set LimitRTPRIO=90 (systemd) / rtprio 90 in /etc/security/limits.conf",
    ));
    out.push(check(
        "RLIMIT_MEMLOCK",
        if memlock == u64::MAX || memlock >= 256 << 20 {
            Level::Ok
        } else {
            Level::Warn
        },
        if memlock == u64::MAX {
            "unlimited".into()
        } else {
            format!("{} KiB", memlock / 1024)
        },
        "set LimitMEMLOCK=infinity (systemd) so mlockall() can lock rt_control's memory",
    ));

    // /dev/shm size for iceoryx2.
    let shm = shm_size_mib(root);
    out.push(match shm {
        Some(mib) if mib >= min_shm_mib => {
            check("/dev/shm size", Level::Ok, format!("{mib} MiB"), "")
        }
        Some(mib) => check(
            "/dev/shm size",
            Level::Fail,
            format!("{mib} MiB < {min_shm_mib} MiB"),
            "mount -o remount,size=1G /dev/shm (and in /etc/fstab)",
        ),
        None => check(
            "/dev/shm size",
            Level::Fail,
            "not mounted".into(),
            "mount a tmpfs on /dev/shm: iceoryx2 keeps its shared memory there",
        ),
    });

    // CAN interfaces of the hardware map.
    for (iface, bitrate, fd, dbitrate) in buses {
        let name = format!("CAN {iface}");
        let base = format!("/sys/class/net/{iface}");
        if !root.join(base.trim_start_matches('/')).exists() {
            out.push(check(
                &name,
                Level::Fail,
                "missing".into(),
                "run `rodyman can-up` as root (brings every bus of the map up with its bitrates)",
            ));
            continue;
        }
        let up = read(root, &format!("{base}/operstate"))
            .map(|s| s.trim().to_string())
            .unwrap_or_default();
        let txq: u64 = read(root, &format!("{base}/tx_queue_len"))
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or(0);
        // The MTU is the one trace of the frame format in sysfs: CANFD_MTU (72) once the
        // controller (or vcan) carries FD frames, CAN_MTU (16) when it does only classical ones.
        // An FD bus on a classical interface cannot send a single frame of the codec; a classical
        // bus on an FD interface means the controller is set up for another bus than the map's.
        let mtu_text = read(root, &format!("{base}/mtu"));
        let mtu: Option<u32> = mtu_text.as_deref().and_then(|s| s.trim().parse().ok());
        let want_mtu = if *fd { CANFD_MTU } else { CAN_MTU };
        let mut problems = Vec::new();
        if up != "up" && up != "unknown" {
            problems.push(format!("state {up}"));
        }
        if txq < u64::from(super::can_up::MIN_TXQUEUELEN) {
            problems.push(format!(
                "txqueuelen {txq} < {} (writes fail at once)",
                super::can_up::MIN_TXQUEUELEN
            ));
        }
        match mtu {
            Some(m) if m == want_mtu => {}
            Some(m) => problems.push(format!(
                "MTU {m}, but the map's bus is {} (needs MTU {want_mtu})",
                if *fd { "CAN FD" } else { "classical CAN" }
            )),
            None => problems.push(format!(
                "MTU {} (needs {want_mtu})",
                mtu_text
                    .as_deref()
                    .map(|t| format!("`{}` unreadable as a number", t.trim()))
                    .unwrap_or_else(|| "not readable".into())
            )),
        }
        let want = match (fd, dbitrate) {
            (true, Some(d)) => format!("{bitrate} bit/s, FD data {d} bit/s"),
            _ => format!("{bitrate} bit/s"),
        };
        let format = if *fd { "CAN FD" } else { "classical" };
        // The bitrates are netlink attributes, not in sysfs: `ip -details -json` reads them.
        let timing = match link_details(root, iface) {
            Some(json) => match parse_link_timing(&json) {
                Ok(t) => t.judge(*bitrate, *fd, *dbitrate),
                Err(e) => Err(format!("`ip -details -json link show` unreadable: {e}")),
            },
            None => Ok(format!(
                "bitrate not read (`ip -details -json link show {iface}` failed), the map \
                 expects {want}"
            )),
        };
        let timing = match timing {
            Ok(found) => found,
            Err(problem) => {
                problems.push(problem);
                String::new()
            }
        };
        out.push(check(
            &name,
            if problems.is_empty() {
                Level::Ok
            } else {
                Level::Fail
            },
            if problems.is_empty() {
                format!("up, txqueuelen {txq}, MTU {want_mtu} ({format}); {timing}")
            } else {
                problems.join(", ")
            },
            "run `rodyman can-up` as root",
        ));
    }

    // Camera.
    out.push(camera_check(root, camera));
    out
}

/// The V4L2 camera, given as a device path or as `rodyman up`'s `v4l2:N` / `v4l2:/dev/...`: it
/// must be a character device (under a fake root, tests, a plain file stands in for one).
fn camera_check(root: &Path, camera: &str) -> Check {
    use std::os::unix::fs::FileTypeExt;
    let fix = "plug in the head RGB-D camera or pass --camera /dev/videoN";
    let device = match camera.strip_prefix("v4l2:") {
        Some(n) if !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) => {
            format!("/dev/video{n}")
        }
        Some(p) => p.to_string(),
        None => camera.to_string(),
    };
    if device.is_empty() {
        return check("camera", Level::Warn, "no camera given".into(), fix);
    }
    let path = root.join(device.trim_start_matches('/'));
    let (level, found) = match std::fs::metadata(&path) {
        Err(_) => (Level::Warn, format!("{device} missing")),
        Ok(m) if m.file_type().is_char_device() || (root != Path::new("/") && m.is_file()) => {
            (Level::Ok, device)
        }
        Ok(_) => (
            Level::Warn,
            format!("{device} is not a character device (not a camera)"),
        ),
    };
    check("camera", level, found, fix)
}

/// The JSON of `ip -details -json link show dev IFACE`: from `ip` on the real file system, from
/// `ip-details/IFACE.json` under a fake root (tests), None when neither answers.
fn link_details(root: &Path, iface: &str) -> Option<String> {
    if root != Path::new("/") {
        return read(root, &format!("ip-details/{iface}.json"));
    }
    let out = std::process::Command::new("ip")
        .args(["-details", "-json", "link", "show", "dev", iface])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).into_owned())
}

/// What the kernel says of a CAN interface's timing (iproute2's `linkinfo`).
#[derive(Debug, Clone, PartialEq)]
pub struct LinkTiming {
    /// `info_kind`: "can" for a controller, "vcan" for a virtual bus, None when absent.
    pub kind: Option<String>,
    /// Nominal bitrate (`info_data.bittiming.bitrate`), once set.
    pub bitrate: Option<u64>,
    /// CAN FD data bitrate (`info_data.data_bittiming.bitrate`), once set.
    pub data_bitrate: Option<u64>,
    /// Whether the controller mode includes FD (`info_data.ctrlmode`).
    pub fd_mode: bool,
}

/// Reads [`LinkTiming`] from the output of `ip -details -json link show dev IFACE`: an array of
/// one link object.
pub fn parse_link_timing(json: &str) -> Result<LinkTiming, String> {
    let v: serde_json::Value = serde_json::from_str(json).map_err(|e| e.to_string())?;
    let link = v
        .as_array()
        .and_then(|a| a.first())
        .ok_or_else(|| "not an array of links".to_string())?;
    let info = link.get("linkinfo");
    let kind = info
        .and_then(|i| i.get("info_kind"))
        .and_then(|k| k.as_str())
        .map(str::to_string);
    let data = info.and_then(|i| i.get("info_data"));
    let rate = |key: &str| {
        data.and_then(|d| d.get(key))
            .and_then(|t| t.get("bitrate"))
            .and_then(|b| b.as_u64())
    };
    let fd_mode = data
        .and_then(|d| d.get("ctrlmode"))
        .and_then(|m| m.as_array())
        .is_some_and(|m| m.iter().any(|x| x.as_str() == Some("FD")));
    Ok(LinkTiming {
        kind,
        bitrate: rate("bittiming"),
        data_bitrate: rate("data_bittiming"),
        fd_mode,
    })
}

impl LinkTiming {
    /// What was found, or the problem, against the map's bus (`bitrate`, `fd`, `data_bitrate`).
    /// A virtual bus has no bitrate and passes; a controller must run the map's bitrates, or
    /// every drive on the bus sees only error frames.
    pub fn judge(
        &self,
        bitrate: u32,
        fd: bool,
        data_bitrate: Option<u32>,
    ) -> Result<String, String> {
        match self.kind.as_deref() {
            Some("vcan") => return Ok("virtual CAN (no bitrate)".into()),
            Some("can") => {}
            other => {
                return Err(format!(
                    "link kind {}, not a CAN controller",
                    other.unwrap_or("unknown")
                ))
            }
        }
        let Some(got) = self.bitrate else {
            return Err(format!("bitrate not set (the map's is {bitrate} bit/s)"));
        };
        let mut problems = Vec::new();
        if got != u64::from(bitrate) {
            problems.push(format!("bitrate {got} bit/s, the map's is {bitrate} bit/s"));
        }
        if fd {
            if !self.fd_mode {
                problems.push("controller not in FD mode".to_string());
            }
            match (self.data_bitrate, data_bitrate) {
                (Some(g), Some(w)) if g != u64::from(w) => {
                    problems.push(format!("FD data bitrate {g} bit/s, the map's is {w} bit/s"))
                }
                (None, Some(w)) => {
                    problems.push(format!("FD data bitrate not set (the map's is {w} bit/s)"))
                }
                _ => {}
            }
        } else if self.fd_mode {
            problems.push("controller in FD mode, the map's bus is classical".to_string());
        }
        if problems.is_empty() {
            Ok(match (fd, self.data_bitrate) {
                (true, Some(d)) => format!("bitrate {got} bit/s, FD data {d} bit/s"),
                _ => format!("bitrate {got} bit/s"),
            })
        } else {
            Err(problems.join(", "))
        }
    }
}

/// MTU of a CAN interface that carries CAN FD frames (`CANFD_MTU`, linux/can.h).
pub const CANFD_MTU: u32 = 72;
/// MTU of a CAN interface limited to classical frames (`CAN_MTU`).
pub const CAN_MTU: u32 = 16;

fn limits() -> (u64, u64) {
    let get = |res: libc::__rlimit_resource_t| {
        let mut r = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit writes into the valid `r` we own.
        let rc = unsafe { libc::getrlimit(res, &mut r) };
        if rc != 0 {
            0
        } else if r.rlim_cur == libc::RLIM_INFINITY {
            u64::MAX
        } else {
            r.rlim_cur
        }
    };
    // Root may raise its own RT priority regardless of the soft limit.
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    let rtprio = if root {
        u64::MAX
    } else {
        get(libc::RLIMIT_RTPRIO)
    };
    (rtprio, get(libc::RLIMIT_MEMLOCK))
}

fn shm_size_mib(root: &Path) -> Option<u64> {
    let mounts = read(root, "/proc/mounts")?;
    let line = mounts
        .lines()
        .find(|l| l.split_whitespace().nth(1) == Some("/dev/shm"))?;
    let opts = line.split_whitespace().nth(3)?;
    if let Some(size) = opts.split(',').find_map(|o| o.strip_prefix("size=")) {
        return parse_size_mib(size);
    }
    // tmpfs without size= defaults to half the RAM.
    let meminfo = read(root, "/proc/meminfo")?;
    let kib: u64 = meminfo
        .lines()
        .find(|l| l.starts_with("MemTotal:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(kib / 2 / 1024)
}

fn parse_size_mib(s: &str) -> Option<u64> {
    let (num, mult) = match s.chars().last()? {
        'k' | 'K' => (&s[..s.len() - 1], 1.0 / 1024.0),
        'm' | 'M' => (&s[..s.len() - 1], 1.0),
        'g' | 'G' => (&s[..s.len() - 1], 1024.0),
        _ => (s, 1.0 / (1024.0 * 1024.0)),
    };
    num.parse::<f64>().ok().map(|v| (v * mult) as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(root: &Path, p: &str, s: &str) {
        let f = root.join(p);
        std::fs::create_dir_all(f.parent().unwrap()).unwrap();
        std::fs::write(f, s).unwrap();
    }

    #[test]
    fn a_fake_rt_machine_with_its_buses_up_passes_and_a_missing_bus_fails_with_the_fix() {
        let d = tempfile::tempdir().unwrap();
        let r = d.path();
        write(r, "sys/kernel/realtime", "1\n");
        write(r, "proc/version", "Linux version 6.1.0-rt PREEMPT_RT\n");
        write(r, "proc/cmdline", "quiet isolcpus=1\n");
        write(r, "proc/mounts", "tmpfs /dev/shm tmpfs rw,size=1g 0 0\n");
        write(r, "sys/class/net/can0/operstate", "up\n");
        write(r, "sys/class/net/can0/tx_queue_len", "1000\n");
        write(r, "sys/class/net/can0/mtu", "72\n");
        write(r, "sys/class/net/can1/operstate", "up\n");
        write(r, "sys/class/net/can1/tx_queue_len", "10\n");
        write(r, "sys/class/net/can1/mtu", "16\n");
        write(r, "dev/video0", "");
        let buses = vec![
            ("can0".to_string(), 1_000_000, true, Some(5_000_000)),
            ("can1".to_string(), 1_000_000, false, None),
            ("can2".to_string(), 1_000_000, false, None),
        ];
        let c = check_all(r, &buses, "/dev/video0", 256);
        let by = |n: &str| c.iter().find(|x| x.name == n).unwrap().clone();
        assert_eq!(by("kernel PREEMPT_RT").level, Level::Ok);
        assert_eq!(by("isolated CPU for rt_control").level, Level::Ok);
        assert_eq!(by("/dev/shm size").level, Level::Ok);
        let can0 = by("CAN can0");
        assert_eq!(can0.level, Level::Ok);
        assert!(
            can0.found.contains("MTU 72") && can0.found.contains("bitrate not read"),
            "{}",
            can0.found
        );
        let can1 = by("CAN can1");
        assert_eq!(can1.level, Level::Fail);
        assert!(can1.found.contains("txqueuelen 10"), "{}", can1.found);
        let can2 = by("CAN can2");
        assert_eq!(can2.level, Level::Fail);
        assert!(can2.fix.contains("rodyman can-up"));
        assert_eq!(by("camera").level, Level::Ok);
    }

    #[test]
    fn a_bus_whose_interface_mtu_is_not_its_frame_formats_fails() {
        let d = tempfile::tempdir().unwrap();
        let r = d.path();
        // (interface, map says FD, MTU file or None for missing)
        let cases = [
            (
                "can0",
                true,
                Some("16\n"),
                "MTU 16, but the map's bus is CAN FD",
            ),
            (
                "can1",
                false,
                Some("72\n"),
                "MTU 72, but the map's bus is classical",
            ),
            ("can2", true, None, "MTU not readable"),
            ("can3", true, Some("x\n"), "`x` unreadable"),
            ("can4", false, Some("16\n"), ""),
            ("can5", true, Some("72\n"), ""),
        ];
        let mut buses = Vec::new();
        for (iface, fd, mtu, _) in cases {
            write(r, &format!("sys/class/net/{iface}/operstate"), "up\n");
            write(r, &format!("sys/class/net/{iface}/tx_queue_len"), "1000\n");
            if let Some(m) = mtu {
                write(r, &format!("sys/class/net/{iface}/mtu"), m);
            }
            buses.push((iface.to_string(), 1_000_000, fd, fd.then_some(5_000_000)));
        }
        let c = check_all(r, &buses, "/dev/video0", 256);
        for (iface, _, _, needle) in cases {
            let got = c.iter().find(|x| x.name == format!("CAN {iface}")).unwrap();
            if needle.is_empty() {
                assert_eq!(got.level, Level::Ok, "{iface}: {}", got.found);
            } else {
                assert_eq!(got.level, Level::Fail, "{iface}: {}", got.found);
                assert!(got.found.contains(needle), "{iface}: {}", got.found);
                assert!(got.fix.contains("rodyman can-up"), "{iface}: {}", got.fix);
            }
        }
    }

    /// `ip -details -json link show dev IFACE` of a CAN controller, in iproute2 6.1's layout.
    fn can_link(iface: &str, ctrlmode: &str, bitrate: u32, dbitrate: Option<u32>) -> String {
        let data = dbitrate
            .map(|d| {
                format!(r#","data_bittiming":{{"bitrate":{d},"sample_point":"0.750","tq":25}}"#)
            })
            .unwrap_or_default();
        format!(
            r#"[{{"ifindex":4,"ifname":"{iface}","flags":["NOARP","UP","LOWER_UP"],"mtu":72,
            "linkinfo":{{"info_kind":"can","info_data":{{"ctrlmode":[{ctrlmode}],
            "state":"ERROR-ACTIVE","restart_ms":0,
            "bittiming":{{"bitrate":{bitrate},"sample_point":"0.800","tq":25}}{data}}}}}}}]"#
        )
    }

    #[test]
    fn a_controller_whose_bitrates_are_not_the_maps_fails_and_a_virtual_bus_passes() {
        let d = tempfile::tempdir().unwrap();
        let r = d.path();
        // (interface, map says FD, ip's JSON, what the report must say, fails)
        let cases: Vec<(&str, bool, String, &str, bool)> = vec![
            (
                "can0",
                true,
                can_link("can0", r#""FD""#, 1_000_000, Some(5_000_000)),
                "bitrate 1000000 bit/s, FD data 5000000 bit/s",
                false,
            ),
            (
                "can1",
                true,
                can_link("can1", r#""FD""#, 500_000, Some(5_000_000)),
                "bitrate 500000 bit/s, the map's is 1000000 bit/s",
                true,
            ),
            (
                "can2",
                true,
                can_link("can2", r#""FD""#, 1_000_000, Some(2_000_000)),
                "FD data bitrate 2000000 bit/s, the map's is 5000000 bit/s",
                true,
            ),
            (
                "can3",
                true,
                can_link("can3", "", 1_000_000, None),
                "controller not in FD mode, FD data bitrate not set",
                true,
            ),
            (
                "can4",
                false,
                can_link("can4", r#""FD""#, 1_000_000, Some(5_000_000)),
                "controller in FD mode, the map's bus is classical",
                true,
            ),
            (
                "can5",
                false,
                r#"[{"ifname":"can5","linkinfo":{"info_kind":"can","info_data":{"ctrlmode":[],"state":"STOPPED"}}}]"#.into(),
                "bitrate not set (the map's is 1000000 bit/s)",
                true,
            ),
            (
                "vcan0",
                true,
                r#"[{"ifindex":3,"ifname":"vcan0","mtu":72,"linkinfo":{"info_kind":"vcan"}}]"#.into(),
                "virtual CAN (no bitrate)",
                false,
            ),
            (
                "eth9",
                false,
                r#"[{"ifname":"eth9","linkinfo":{"info_kind":"dummy"}}]"#.into(),
                "link kind dummy, not a CAN controller",
                true,
            ),
            ("can6", false, "{truncated".into(), "unreadable", true),
        ];
        let mut buses = Vec::new();
        for (iface, fd, json, _, _) in &cases {
            write(r, &format!("sys/class/net/{iface}/operstate"), "up\n");
            write(r, &format!("sys/class/net/{iface}/tx_queue_len"), "1000\n");
            let mtu = if *fd { "72\n" } else { "16\n" };
            write(r, &format!("sys/class/net/{iface}/mtu"), mtu);
            write(r, &format!("ip-details/{iface}.json"), json);
            buses.push((iface.to_string(), 1_000_000, *fd, fd.then_some(5_000_000)));
        }
        let c = check_all(r, &buses, "/dev/video0", 256);
        for (iface, _, _, needle, fails) in &cases {
            let got = c.iter().find(|x| x.name == format!("CAN {iface}")).unwrap();
            let want = if *fails { Level::Fail } else { Level::Ok };
            assert_eq!(got.level, want, "{iface}: {}", got.found);
            assert!(got.found.contains(needle), "{iface}: {}", got.found);
        }
    }

    #[test]
    fn an_ordinary_machine_warns_about_rt_and_fails_on_a_small_shm() {
        let d = tempfile::tempdir().unwrap();
        let r = d.path();
        write(
            r,
            "proc/version",
            "Linux version 6.1.0-amd64 SMP PREEMPT_DYNAMIC\n",
        );
        write(r, "proc/cmdline", "quiet\n");
        write(
            r,
            "proc/mounts",
            "tmpfs /dev/shm tmpfs rw,size=65536k 0 0\n",
        );
        let c = check_all(r, &[], "/dev/video0", 256);
        let by = |n: &str| c.iter().find(|x| x.name == n).unwrap().clone();
        assert_eq!(by("kernel PREEMPT_RT").level, Level::Warn);
        assert_eq!(by("isolated CPU for rt_control").level, Level::Warn);
        let shm = by("/dev/shm size");
        assert_eq!(shm.level, Level::Fail);
        assert!(shm.found.starts_with("64 MiB"), "{}", shm.found);
        assert_eq!(by("camera").level, Level::Warn);
    }

    #[test]
    fn the_camera_is_a_character_device_given_as_a_path_or_as_v4l2_n() {
        let d = tempfile::tempdir().unwrap();
        let r = d.path();
        write(r, "dev/video0", "");
        std::fs::create_dir_all(r.join("dev/video3")).unwrap();
        for (spec, level, says) in [
            ("/dev/video0", Level::Ok, "/dev/video0"),
            ("v4l2:0", Level::Ok, "/dev/video0"),
            ("v4l2:/dev/video0", Level::Ok, "/dev/video0"),
            ("v4l2:2", Level::Warn, "/dev/video2 missing"),
            ("/dev/video3", Level::Warn, "not a character device"),
            ("", Level::Warn, "no camera given"),
        ] {
            let c = camera_check(r, spec);
            assert_eq!(c.level, level, "{spec}: {}", c.found);
            assert!(c.found.contains(says), "{spec}: {}", c.found);
        }
        // On the real file system a regular file is no camera; /dev/null is a character device.
        let real = Path::new("/");
        let c = camera_check(real, "/etc/passwd");
        assert_eq!(c.level, Level::Warn, "{}", c.found);
        assert!(c.found.contains("not a character device"), "{}", c.found);
        assert_eq!(camera_check(real, "/dev/null").level, Level::Ok);
    }

    #[test]
    fn sizes_parse_with_their_suffixes() {
        assert_eq!(parse_size_mib("1g"), Some(1024));
        assert_eq!(parse_size_mib("65536k"), Some(64));
        assert_eq!(parse_size_mib("12M"), Some(12));
        assert_eq!(parse_size_mib("junk"), None);
    }

    #[test]
    fn unbound_kernel_work_on_the_loops_cpu_warns_with_the_mask_that_keeps_it_off() {
        let d = tempfile::tempdir().unwrap();
        let r = d.path();
        let mask = "sys/devices/virtual/workqueue/cpumask";
        write(r, mask, "f\n");
        let c = unbound_work_check(r, Some(1));
        assert_eq!(c.level, Level::Warn);
        assert!(c.fix.contains("echo d > "), "{}", c.fix);
        write(r, mask, "d\n");
        assert_eq!(unbound_work_check(r, Some(1)).level, Level::Ok);
        assert_eq!(unbound_work_check(r, None).level, Level::Warn);
        write(r, mask, "garbage\n");
        let c = unbound_work_check(r, Some(1));
        assert_eq!(c.level, Level::Warn);
        assert!(c.found.contains("garbage"), "{}", c.found);
        std::fs::remove_file(r.join(mask)).unwrap();
        assert!(unbound_work_check(r, Some(1))
            .found
            .contains("not readable"));
    }
}
