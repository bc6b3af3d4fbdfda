//! `rodyman bench` kind `rt_loop`. Not implemented yet: owned by its issue.

/// Entry point.
pub fn run(_args: &[String]) -> anyhow::Result<()> {
    anyhow::bail!("benchmark `rt_loop` is not implemented yet")
}
