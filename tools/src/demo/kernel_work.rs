//! Keeping the kernel's unbound work off the loop's reserved CPU for a demo run.
//!
//! Why: the kernel here is built without kernel preemption (`Dynamic Preempt: none` in its boot
//! log), so a kworker of an unbound workqueue (writeback of the logs and figures the stack
//! writes, block I/O punting) that the scheduler places on the reserved CPU holds it until the
//! work yields, however high the loop's SCHED_FIFO priority. The set of CPUs such work may use is
//! `/sys/devices/virtual/workqueue/cpumask` (a hex CPU bitmap). On the robot, `isolcpus=` keeps
//! unbound work off the isolated CPU already (docs/ROBOT.md); on a VM without it, the demo narrows
//! the mask to the other CPUs for the run and puts the old one back when it ends.
//! Measured on this 2-core VM (2026-12-21), demos whose loop CPU lost at most 10 ms to the host:
//! 0 deadlines missed outside start-up in 4 runs with the mask narrowed, 2 to 20 in 4 without.

use std::path::{Path, PathBuf};

/// Where the kernel keeps the unbound workqueues' CPU mask.
pub const UNBOUND_CPUMASK: &str = "/sys/devices/virtual/workqueue/cpumask";

/// Why a CPU mask file could not be read or written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MaskError {
    /// Reading or writing the file failed (no such file on old kernels, EPERM without root).
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        reason: String,
    },
    /// The file's text is not a hex CPU bitmap.
    #[error("{path}: `{text}` is not a hex CPU bitmap")]
    Parse {
        /// The file.
        path: String,
        /// What it held.
        text: String,
    },
    /// No CPU would be left for the work.
    #[error("an empty CPU set leaves unbound kernel work nowhere to run")]
    Empty,
}

/// The kernel's bitmap text for a CPU set: hex, 32 CPUs per comma-separated group, the highest
/// group first (what `cpumask_parse` reads, e.g. `1` for CPU 0, `ffffffff,00000001`).
pub fn format_cpu_mask(cpus: &[usize]) -> Result<String, MaskError> {
    let Some(&top) = cpus.iter().max() else {
        return Err(MaskError::Empty);
    };
    let mut groups = vec![0u32; top / 32 + 1];
    for &c in cpus {
        groups[c / 32] |= 1 << (c % 32);
    }
    let mut text = format!("{:x}", groups[groups.len() - 1]);
    for g in groups.iter().rev().skip(1) {
        text.push_str(&format!(",{g:08x}"));
    }
    Ok(text)
}

/// The CPUs of a bitmap text as the kernel prints it (see [`format_cpu_mask`]).
pub fn parse_cpu_mask(text: &str) -> Option<Vec<usize>> {
    let mut cpus = Vec::new();
    let groups: Vec<&str> = text.trim().split(',').collect();
    for (i, g) in groups.iter().rev().enumerate() {
        if g.is_empty() || g.len() > 8 {
            return None;
        }
        let bits = u32::from_str_radix(g, 16).ok()?;
        cpus.extend((0..32).filter(|b| bits >> b & 1 == 1).map(|b| i * 32 + b));
    }
    Some(cpus)
}

/// Reads the CPUs of the mask file at `path`.
pub fn read_mask(path: &Path) -> Result<Vec<usize>, MaskError> {
    read_mask_text(path).map(|(cpus, _)| cpus)
}

/// The CPUs of the mask file at `path` and its text as read (trimmed).
fn read_mask_text(path: &Path) -> Result<(Vec<usize>, String), MaskError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_error(path, &e))?;
    let text = text.trim().to_string();
    match parse_cpu_mask(&text) {
        Some(cpus) => Ok((cpus, text)),
        None => Err(MaskError::Parse {
            path: path.display().to_string(),
            text,
        }),
    }
}

fn io_error(path: &Path, e: &std::io::Error) -> MaskError {
    MaskError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// A narrowed mask; dropping it writes the previous one back.
#[derive(Debug)]
pub struct NarrowedMask {
    path: PathBuf,
    previous: String,
}

impl NarrowedMask {
    /// Restricts the mask at `path` to `cpus`. Returns `Ok(None)` when it already was.
    pub fn narrow(path: &Path, cpus: &[usize]) -> Result<Option<Self>, MaskError> {
        let (before, previous) = read_mask_text(path)?;
        if before.iter().all(|c| cpus.contains(c)) {
            return Ok(None);
        }
        std::fs::write(path, format_cpu_mask(cpus)?).map_err(|e| io_error(path, &e))?;
        Ok(Some(NarrowedMask {
            path: path.to_path_buf(),
            previous,
        }))
    }

    /// The mask text that is put back.
    pub fn previous(&self) -> &str {
        &self.previous
    }
}

impl Drop for NarrowedMask {
    fn drop(&mut self) {
        if let Err(e) = std::fs::write(&self.path, &self.previous) {
            eprintln!(
                "[demo] could not restore {} to `{}`: {e}",
                self.path.display(),
                self.previous
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_sets_and_kernel_bitmaps_convert_both_ways() {
        assert_eq!(format_cpu_mask(&[0]).unwrap(), "1");
        assert_eq!(format_cpu_mask(&[0, 1]).unwrap(), "3");
        assert_eq!(format_cpu_mask(&[0, 33]).unwrap(), "2,00000001");
        assert_eq!(format_cpu_mask(&[]), Err(MaskError::Empty));
        assert_eq!(parse_cpu_mask("3\n"), Some(vec![0, 1]));
        assert_eq!(parse_cpu_mask("2,00000001"), Some(vec![0, 33]));
        // What a 64-CPU kernel prints for all of them.
        assert_eq!(parse_cpu_mask("ffffffff,ffffffff").unwrap().len(), 64);
        for bad in ["", "xyz", "1,,2", "123456789"] {
            assert_eq!(parse_cpu_mask(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn a_narrowed_mask_is_written_and_the_old_one_put_back_on_drop() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let f = dir.join("cpumask");
        std::fs::write(&f, "3\n").unwrap();
        {
            let g = NarrowedMask::narrow(&f, &[0]).unwrap().expect("narrowed");
            assert_eq!(g.previous(), "3");
            assert_eq!(read_mask(&f).unwrap(), vec![0]);
        }
        assert_eq!(read_mask(&f).unwrap(), vec![0, 1]);
        // Already inside the set: nothing written, nothing to restore.
        std::fs::write(&f, "1\n").unwrap();
        assert!(NarrowedMask::narrow(&f, &[0]).unwrap().is_none());
        // Bad contents and a missing file are errors, not panics.
        std::fs::write(&f, "not a mask").unwrap();
        assert!(matches!(
            NarrowedMask::narrow(&f, &[0]),
            Err(MaskError::Parse { .. })
        ));
        assert!(matches!(
            NarrowedMask::narrow(&dir.join("missing"), &[0]),
            Err(MaskError::Io { .. })
        ));
    }
}
