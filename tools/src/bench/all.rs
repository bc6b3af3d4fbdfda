//! `rodyman bench` kind `all`. Not implemented yet: owned by its issue.

/// Entry point.
pub fn run(_args: &[String]) -> anyhow::Result<()> {
    anyhow::bail!("benchmark `all` is not implemented yet")
}
