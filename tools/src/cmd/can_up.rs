//! `rodyman can-up`: brings every CAN bus of the hardware map up with its bitrate (and CAN FD data
//! bitrate) and a transmit queue long enough for a 1 kHz cycle. The default `txqueuelen` of 10
//! makes a burst of one SYNC plus the RPDOs of six drives fail with ENOBUFS at once.
//!
//! `--dry-run` prints the `ip` commands instead of running them (for review, or for a system's
//! own network configuration); `--vcan` creates virtual buses with the map's names (HIL, tests).

use std::process::Command;

use anyhow::{Context, Result};

#[derive(clap::Parser, Debug)]
#[command(about = "Bring the hardware map's CAN buses up (bitrate, FD, txqueuelen)")]
struct Args {
    /// Hardware map (default: /etc/rodyman/rodyman.toml when installed, else the shipped map).
    #[arg(long)]
    map: Option<std::path::PathBuf>,
    /// Print the commands instead of running them.
    #[arg(long)]
    dry_run: bool,
    /// Create virtual CAN (vcan) interfaces with the map's names instead of configuring real ones.
    #[arg(long)]
    vcan: bool,
    /// Transmit queue length (at least 100: a 1 kHz cycle queues a frame per drive, and a
    /// short queue makes writes fail with ENOBUFS).
    #[arg(long, default_value_t = 1000)]
    txqueuelen: u32,
}

/// The shortest transmit queue `rodyman check-system` accepts.
pub const MIN_TXQUEUELEN: u32 = 100;

/// One bus to bring up.
#[derive(Debug, Clone, PartialEq)]
pub struct BusSpec {
    /// Interface name.
    pub interface: String,
    /// Nominal (arbitration) bitrate, bit/s.
    pub bitrate: u32,
    /// CAN FD.
    pub fd: bool,
    /// CAN FD data-phase bitrate, bit/s.
    pub data_bitrate: Option<u32>,
}

impl From<&hw_config::map::BusConfig> for BusSpec {
    fn from(b: &hw_config::map::BusConfig) -> Self {
        BusSpec {
            interface: b.interface.clone(),
            bitrate: b.bitrate,
            fd: b.fd,
            data_bitrate: b.data_bitrate,
        }
    }
}

/// The `ip` command lines that bring `bus` up.
pub fn commands(bus: &BusSpec, vcan: bool, txqueuelen: u32) -> Result<Vec<Vec<String>>> {
    let i = bus.interface.clone();
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<String>>();
    let mut out = Vec::new();
    if vcan {
        out.push(s(&["modprobe", "vcan"]));
        out.push(s(&["ip", "link", "add", "dev", &i, "type", "vcan"]));
        // vcan carries FD frames with MTU CANFD_MTU and only classical ones with CAN_MTU; it is
        // created with 72, so a classical bus is set to 16 like a real classical controller
        // (`rodyman check-system` expects the MTU of the map's frame format).
        let mtu = if bus.fd {
            super::check_system::CANFD_MTU
        } else {
            super::check_system::CAN_MTU
        };
        out.push(s(&["ip", "link", "set", &i, "mtu", &mtu.to_string()]));
    } else {
        out.push(s(&["ip", "link", "set", &i, "down"]));
        let mut c = s(&["ip", "link", "set", &i, "type", "can", "bitrate"]);
        c.push(bus.bitrate.to_string());
        if bus.fd {
            let d = bus
                .data_bitrate
                .with_context(|| format!("bus {i} is CAN FD but the map gives no data_bitrate"))?;
            c.extend(s(&["dbitrate", &d.to_string(), "fd", "on"]));
        } else {
            // A controller left in FD mode by an earlier setup stays there unless told.
            c.extend(s(&["fd", "off"]));
        }
        // Bus-off recovery by the controller after 100 ms instead of staying off for good.
        c.extend(s(&["restart-ms", "100"]));
        out.push(c);
    }
    out.push(s(&[
        "ip",
        "link",
        "set",
        &i,
        "txqueuelen",
        &txqueuelen.to_string(),
    ]));
    out.push(s(&["ip", "link", "set", &i, "up"]));
    Ok(out)
}

/// Entry point.
pub fn run(args: &[String]) -> Result<()> {
    let a: Args = crate::cli::parse("can-up", args)?;
    anyhow::ensure!(
        a.txqueuelen >= MIN_TXQUEUELEN,
        "--txqueuelen {} is below {MIN_TXQUEUELEN}: writes at 1 kHz would fail with ENOBUFS \
         (and `rodyman check-system` would fail the bus)",
        a.txqueuelen
    );
    let map_path = crate::cli::robot_map("can-up", a.map.as_deref(), std::path::Path::new("/"));
    let map = hw_config::map::HardwareMap::load_validated(map_path.as_deref())?;
    for b in &map.buses {
        let spec = BusSpec::from(b);
        for c in commands(&spec, a.vcan, a.txqueuelen)? {
            if a.dry_run {
                crate::outln!("{}", c.join(" "))?;
                continue;
            }
            eprintln!("$ {}", c.join(" "));
            let st = Command::new(&c[0])
                .args(&c[1..])
                .status()
                .with_context(|| format!("cannot run {}", c[0]))?;
            // An existing vcan is fine on a re-run: `ip link add` then fails with "File exists".
            let tolerated = a.vcan && c.get(2).map(String::as_str) == Some("add");
            anyhow::ensure!(
                st.success() || tolerated,
                "`{}` failed ({st}); is the interface {} present and are you root?",
                c.join(" "),
                spec.interface
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_transmit_queue_shorter_than_check_system_accepts_is_refused_before_any_command() {
        for q in ["0", "10", "99"] {
            let args: Vec<String> = ["--dry-run", "--txqueuelen", q]
                .iter()
                .map(|s| s.to_string())
                .collect();
            let e = run(&args).unwrap_err().to_string();
            assert!(
                e.contains(&format!("--txqueuelen {q} is below 100")) && e.contains("ENOBUFS"),
                "{e}"
            );
        }
    }

    #[test]
    fn an_fd_bus_gets_both_bitrates_and_a_long_queue() {
        let b = BusSpec {
            interface: "can1".into(),
            bitrate: 1_000_000,
            fd: true,
            data_bitrate: Some(5_000_000),
        };
        let c = commands(&b, false, 1000).unwrap();
        let joined: Vec<String> = c.iter().map(|x| x.join(" ")).collect();
        assert_eq!(joined[0], "ip link set can1 down");
        assert_eq!(
            joined[1],
            "ip link set can1 type can bitrate 1000000 dbitrate 5000000 fd on restart-ms 100"
        );
        assert_eq!(joined[2], "ip link set can1 txqueuelen 1000");
        assert_eq!(joined[3], "ip link set can1 up");
    }

    #[test]
    fn a_classical_bus_turns_fd_off_and_its_vcan_gets_the_classical_mtu() {
        let b = BusSpec {
            interface: "can3".into(),
            bitrate: 500_000,
            fd: false,
            data_bitrate: None,
        };
        let joined: Vec<String> = commands(&b, false, 1000)
            .unwrap()
            .iter()
            .map(|x| x.join(" "))
            .collect();
        assert_eq!(
            joined[1],
            "ip link set can3 type can bitrate 500000 fd off restart-ms 100"
        );
        let joined: Vec<String> = commands(&b, true, 1000)
            .unwrap()
            .iter()
            .map(|x| x.join(" "))
            .collect();
        assert!(
            joined.contains(&"ip link set can3 mtu 16".to_string()),
            "{joined:?}"
        );
    }

    #[test]
    fn an_fd_bus_without_data_bitrate_is_refused_with_the_bus_named() {
        let b = BusSpec {
            interface: "can2".into(),
            bitrate: 1_000_000,
            fd: true,
            data_bitrate: None,
        };
        let e = commands(&b, false, 1000).unwrap_err().to_string();
        assert!(e.contains("can2") && e.contains("data_bitrate"), "{e}");
    }

    #[test]
    fn vcan_buses_are_created_with_the_fd_mtu() {
        let b = BusSpec {
            interface: "can0".into(),
            bitrate: 1_000_000,
            fd: true,
            data_bitrate: Some(5_000_000),
        };
        let c: Vec<String> = commands(&b, true, 500)
            .unwrap()
            .iter()
            .map(|x| x.join(" "))
            .collect();
        assert!(c.contains(&"ip link add dev can0 type vcan".to_string()));
        assert!(c.contains(&"ip link set can0 mtu 72".to_string()));
        assert!(c.contains(&"ip link set can0 txqueuelen 500".to_string()));
    }
}
