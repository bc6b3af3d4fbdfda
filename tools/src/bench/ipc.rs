//! `rodyman bench` kind `ipc`. Not implemented yet: owned by its issue.

/// Entry point.
pub fn run(_args: &[String]) -> anyhow::Result<()> {
    anyhow::bail!("benchmark `ipc` is not implemented yet")
}
