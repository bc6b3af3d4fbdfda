//! `rodyman kin` (DESIGN.md section 9): forward kinematics and Jacobian of the chain between two
//! links of any URDF, as one JSON object on stdout:
//! `{"joints": [...], "position": [x,y,z], "rotation": [[3x3 row-major]], "jacobian": [[6 rows of n]]}`.
//!
//! The Jacobian follows the stack's convention (hw_config::kinematics): linear rows first, axes of
//! the base link, reference point at the tip link origin. Mimic joints follow their leader, which is
//! the chain variable named in `joints`.

use std::path::PathBuf;

use anyhow::Context;
use hw_config::kinematics::DynChain;
use serde::Serialize;

/// Arguments of `rodyman kin`.
#[derive(Debug, clap::Parser)]
#[command(about = "Forward kinematics and Jacobian of a chain of a URDF (JSON on stdout)")]
struct Args {
    /// URDF file (default: the embedded RoDyMan model).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Base link of the chain.
    #[arg(long)]
    base: String,
    /// Tip link of the chain.
    #[arg(long)]
    tip: String,
    /// Joint values, comma-separated, in the order of the chain's joints (rad or m).
    #[arg(long, allow_hyphen_values = true, default_value = "")]
    q: String,
}

#[derive(Debug, Serialize)]
struct Output {
    joints: Vec<String>,
    position: [f64; 3],
    rotation: [[f64; 3]; 3],
    jacobian: Vec<Vec<f64>>,
}

/// Parses `v1,v2,...` (empty: no values); refuses anything that is not a finite number.
fn parse_q(s: &str) -> anyhow::Result<Vec<f64>> {
    if s.trim().is_empty() {
        return Ok(Vec::new());
    }
    s.split(',')
        .enumerate()
        .map(|(i, v)| {
            let x: f64 = v.trim().parse().map_err(|_| {
                anyhow::anyhow!("--q value {} `{}` is not a number", i + 1, v.trim())
            })?;
            anyhow::ensure!(
                x.is_finite(),
                "--q value {} `{}` is not finite",
                i + 1,
                v.trim()
            );
            Ok(x)
        })
        .collect()
}

/// Entry point.
pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a: Args = crate::cli::parse("kin", args)?;
    let robot = match &a.urdf {
        Some(p) => hw_config::model::load_urdf(p)?,
        None => hw_config::model::rodyman_urdf(),
    };
    let q = parse_q(&a.q)?;
    let chain = DynChain::from_urdf(&robot, &a.base, &a.tip)?;
    let (pose, jac) = chain
        .fk_jacobian(&q)
        .with_context(|| format!("chain {} -> {}", a.base, a.tip))?;
    let p = pose.translation.vector;
    let r = pose.rotation.to_rotation_matrix();
    let out = Output {
        joints: chain.joint_names().to_vec(),
        position: [p.x, p.y, p.z],
        rotation: std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)])),
        jacobian: (0..6)
            .map(|row| (0..chain.dof()).map(|c| jac[(row, c)]).collect())
            .collect(),
    };
    crate::outln!("{}", serde_json::to_string(&out)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse_q;

    #[test]
    fn joint_values_parse_with_signs_spaces_and_exponents() {
        assert_eq!(parse_q("0.1, -2,3e-1").unwrap(), vec![0.1, -2.0, 0.3]);
        assert!(parse_q("").unwrap().is_empty());
    }

    #[test]
    fn a_non_number_or_non_finite_joint_value_is_named_in_the_error() {
        let e = parse_q("0.1,abc").unwrap_err().to_string();
        assert!(e.contains("value 2") && e.contains("abc"), "{e}");
        let e = parse_q("NaN").unwrap_err().to_string();
        assert!(e.contains("not finite"), "{e}");
    }
}
