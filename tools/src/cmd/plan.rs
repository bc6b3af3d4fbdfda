//! `rodyman plan` (DESIGN.md section 9). Not implemented yet: owned by its issue.

/// Entry point.
pub fn run(_args: &[String]) -> anyhow::Result<()> {
    anyhow::bail!("`plan` is not implemented yet")
}
