//! `rodyman hwmap [--map FILE] [--urdf FILE] [--json]`: validates a hardware map against the robot
//! model and prints each CAN bus's load at the control rate (hw_config::map: frame formulas).
//!
//! The loads are printed first (a table on stdout, or JSON), then a map that fails validation exits
//! non-zero with one line naming the entry and its line in the file.

use std::path::PathBuf;

use hw_config::map::{HardwareMap, MAX_BUS_LOAD};
use serde::Serialize;

/// Arguments of `rodyman hwmap`.
#[derive(Debug, clap::Parser)]
#[command(about = "Validate a hardware map and print each bus's load")]
struct Args {
    /// Hardware map (default: the embedded hw_config/config/rodyman.toml).
    #[arg(long)]
    map: Option<PathBuf>,
    /// URDF to validate against (default: the map's `urdf`, else the embedded model).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// JSON on stdout instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct Report<'a> {
    map: &'a str,
    urdf: String,
    period_us: u32,
    max_load: f64,
    valid: bool,
    buses: Vec<hw_config::map::BusLoad>,
}

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a: Args = crate::cli::parse("hwmap", args)?;
    let map = match &a.map {
        Some(p) => HardwareMap::load(p)?,
        None => HardwareMap::default_map(),
    };
    let (robot, urdf_name) = match &a.urdf {
        Some(p) => (hw_config::model::load_urdf(p)?, p.display().to_string()),
        None => (
            map.robot()?,
            map.urdf
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "<embedded rodyman.urdf>".into()),
        ),
    };
    let verdict = map.validate(&robot);
    let loads = map.bus_loads();
    if a.json {
        let report = Report {
            map: map.origin(),
            urdf: urdf_name,
            period_us: map.rt.period_us,
            max_load: MAX_BUS_LOAD,
            valid: verdict.is_ok(),
            buses: loads,
        };
        crate::outln!("{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        crate::outln!(
            "map {}  urdf {}  cycle {} us  limit {:.0} % (worst-case bit stuffing)",
            map.origin(),
            urdf_name,
            map.rt.period_us,
            100.0 * MAX_BUS_LOAD
        )?;
        crate::outln!(
            "{:<16} {:<8} {:<14} {:>6} {:>7} {:>8} {:>10}  joints",
            "bus",
            "iface",
            "rate",
            "drives",
            "frames",
            "load %",
            "unstuffed"
        )?;
        for l in &loads {
            let bus = map.bus(&l.name);
            let rate = match bus {
                Some(b) if b.fd => format!(
                    "FD {}/{}M",
                    f64::from(b.bitrate) / 1e6,
                    f64::from(b.data_bitrate.unwrap_or(b.bitrate)) / 1e6
                ),
                Some(b) => format!("{}M", f64::from(b.bitrate) / 1e6),
                None => "?".into(),
            };
            crate::outln!(
                "{:<16} {:<8} {:<14} {:>6} {:>7} {:>8.1} {:>10.1}  {}",
                l.name,
                l.interface,
                rate,
                l.drives.len(),
                l.frames_per_cycle,
                100.0 * l.load,
                100.0 * l.load_unstuffed,
                l.drives.join(",")
            )?;
        }
    }
    verdict?;
    if !a.json {
        crate::outln!(
            "valid: {} drives on {} buses",
            map.drives.len(),
            map.buses.len()
        )?;
    }
    Ok(())
}
