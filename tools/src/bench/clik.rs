//! `rodyman bench` kind `clik`. Not implemented yet: owned by its issue.

/// Entry point.
pub fn run(_args: &[String]) -> anyhow::Result<()> {
    anyhow::bail!("benchmark `clik` is not implemented yet")
}
