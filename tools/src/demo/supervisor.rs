//! Starts, watches and stops the processes of the stack for `rodyman demo` (and the deployment
//! command): each child gets its own log file, its own process group (so a Ctrl-C reaches only the
//! supervisor, which then stops the children in a fixed order), and is reported when it dies.

use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

static STOP_REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_sig: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    STOP_REQUESTED.store(true, Ordering::SeqCst);
}

/// Installs SIGINT/SIGTERM handlers that request a clean stop instead of killing the supervisor.
pub fn install_stop_handler() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: `on_signal` is an `extern "C"` function that only performs an atomic store,
        // which is async-signal-safe; the handler stays valid for the process lifetime.
        unsafe {
            libc::signal(sig, on_signal as *const () as libc::sighandler_t);
        }
    }
}

/// Whether Ctrl-C (or SIGTERM) was received.
pub fn stop_requested() -> bool {
    STOP_REQUESTED.load(Ordering::SeqCst)
}

/// One supervised child process.
#[derive(Debug)]
pub struct Managed {
    /// Short name used in logs and the report.
    pub name: String,
    /// The command line, for the report.
    pub command_line: String,
    /// Log file of its stdout and stderr.
    pub log: PathBuf,
    child: Option<Child>,
    /// Exit status once it ended.
    pub exit: Option<std::process::ExitStatus>,
}

/// The set of children, stopped in reverse start order.
#[derive(Debug, Default)]
pub struct Supervisor {
    children: Vec<Managed>,
    log_dir: PathBuf,
}

impl Supervisor {
    /// A supervisor writing child logs under `log_dir`.
    pub fn new(log_dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(log_dir)
            .with_context(|| format!("cannot create log directory {}", log_dir.display()))?;
        Ok(Supervisor {
            children: Vec::new(),
            log_dir: log_dir.to_path_buf(),
        })
    }

    /// Starts `program args` as child `name`.
    pub fn spawn(&mut self, name: &str, program: &Path, args: &[String]) -> Result<()> {
        let log = self.log_dir.join(format!("{name}.log"));
        let out = File::create(&log).with_context(|| format!("cannot create {}", log.display()))?;
        let err = out.try_clone()?;
        let mut cmd = Command::new(program);
        cmd.args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::from(out))
            .stderr(Stdio::from(err))
            // Own process group: the terminal's Ctrl-C goes to the supervisor only, which stops
            // the children in order (rt_control last, so the robot is never left without control
            // while the planner still streams).
            .process_group(0);
        let command_line = format!(
            "{} {}",
            program.display(),
            args.iter()
                .map(|a| a.as_str())
                .collect::<Vec<_>>()
                .join(" ")
        );
        let child = cmd
            .spawn()
            .with_context(|| format!("cannot start {name} ({})", program.display()))?;
        eprintln!(
            "[demo] started {name} (pid {}), log {}",
            child.id(),
            log.display()
        );
        self.children.push(Managed {
            name: name.into(),
            command_line,
            log,
            child: Some(child),
            exit: None,
        });
        Ok(())
    }

    /// Pid of child `name` while it runs.
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.children
            .iter()
            .find(|c| c.name == name)
            .and_then(|c| c.child.as_ref().map(|ch| ch.id()))
    }

    /// Names of children that exited since the last call, with their status.
    pub fn reap(&mut self) -> Vec<(String, std::process::ExitStatus)> {
        let mut ended = Vec::new();
        for c in &mut self.children {
            if let Some(ch) = c.child.as_mut() {
                if let Ok(Some(st)) = ch.try_wait() {
                    c.exit = Some(st);
                    c.child = None;
                    ended.push((c.name.clone(), st));
                }
            }
        }
        ended
    }

    /// Sends `signal` to child `name` (for fault-injection runs).
    pub fn signal(&self, name: &str, signal: libc::c_int) -> Result<()> {
        let pid = self
            .pid(name)
            .with_context(|| format!("{name} is not running"))?;
        // SAFETY: kill(2) with a pid we spawned and still own (not yet reaped).
        let rc = unsafe { libc::kill(pid as libc::pid_t, signal) };
        anyhow::ensure!(
            rc == 0,
            "kill({pid}) failed: {}",
            std::io::Error::last_os_error()
        );
        Ok(())
    }

    /// Waits for child `name` to exit by itself, up to `timeout`.
    pub fn wait_for(&mut self, name: &str, timeout: Duration) -> Option<std::process::ExitStatus> {
        let t0 = Instant::now();
        loop {
            self.reap();
            if let Some(c) = self.children.iter().find(|c| c.name == name) {
                if c.child.is_none() {
                    return c.exit;
                }
            } else {
                return None;
            }
            if t0.elapsed() > timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Restarts child `name` with its original command line (after it was killed).
    pub fn restart(&mut self, name: &str, program: &Path, args: &[String]) -> Result<()> {
        self.children
            .retain(|c| c.name != name || c.child.is_some());
        anyhow::ensure!(self.pid(name).is_none(), "{name} still runs");
        self.spawn(name, program, args)
    }

    /// Stops every child: SIGTERM in reverse start order, then SIGKILL after `grace`.
    pub fn stop_all(&mut self, grace: Duration) {
        for i in (0..self.children.len()).rev() {
            let name = self.children[i].name.clone();
            if self.children[i].child.is_none() {
                continue;
            }
            let _ = self.signal(&name, libc::SIGTERM);
            if self.wait_for(&name, grace).is_none() {
                eprintln!("[demo] {name} did not stop within {grace:?}: killing it");
                let _ = self.signal(&name, libc::SIGKILL);
                let _ = self.wait_for(&name, Duration::from_secs(2));
            }
        }
    }

    /// Every child, for the report.
    pub fn children(&self) -> &[Managed] {
        &self.children
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.stop_all(Duration::from_secs(3));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn children_are_stopped_in_reverse_order_and_their_exit_is_recorded() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Supervisor::new(dir.path()).unwrap();
        s.spawn("a", Path::new("/bin/sleep"), &["30".into()])
            .unwrap();
        s.spawn(
            "b",
            Path::new("/bin/sh"),
            &["-c".into(), "echo hello; exit 3".into()],
        )
        .unwrap();
        let st = s.wait_for("b", Duration::from_secs(10)).unwrap();
        assert_eq!(st.code(), Some(3));
        assert!(std::fs::read_to_string(dir.path().join("b.log"))
            .unwrap()
            .contains("hello"));
        assert!(s.pid("a").is_some());
        s.stop_all(Duration::from_secs(5));
        assert!(s.pid("a").is_none());
        let a = s.children().iter().find(|c| c.name == "a").unwrap();
        assert!(a.exit.is_some(), "sleep was reaped after SIGTERM");
    }

    #[test]
    fn a_missing_program_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Supervisor::new(dir.path()).unwrap();
        let e = s
            .spawn("x", Path::new("/nonexistent/prog"), &[])
            .unwrap_err();
        assert!(format!("{e:#}").contains("cannot start x"), "{e:#}");
    }
}
