//! The one error type of configuration loading and validation ([`ConfigError`]).
//!
//! Every message names the file (or `<embedded>`), the line when one is known, and the entry, so
//! that an operator can fix a hardware map or URDF without reading code.

use std::path::PathBuf;

/// Why a URDF or hardware map could not be loaded or is refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The URDF is not well-formed XML or not a URDF.
    #[error("malformed URDF {origin}: {message}")]
    Urdf {
        /// File name or `<embedded>`.
        origin: String,
        /// Parser message, on one line.
        message: String,
    },
    /// The TOML does not parse or does not match the hardware-map schema.
    #[error("{origin}:{line}: {message}")]
    Toml {
        /// File name or `<embedded>`.
        origin: String,
        /// 1-based line of the error (0 when the parser gives no position).
        line: usize,
        /// Parser message, on one line.
        message: String,
    },
    /// The map parses but is inconsistent with itself or with the URDF.
    #[error("{origin}:{}: {entry}: {message}{}", line.map(|l| l.to_string()).unwrap_or_else(|| "?".into()), if *others > 0 { format!(" (and {others} more problem(s))") } else { String::new() })]
    Invalid {
        /// File name or `<embedded>`.
        origin: String,
        /// 1-based line of the entry, when the map came from text.
        line: Option<usize>,
        /// The entry, e.g. `drives[3] (arm_left_2_joint)` or `buses[1] (can1)`.
        entry: String,
        /// What is wrong.
        message: String,
        /// How many further problems [`crate::map::HardwareMap::problems`] found.
        others: usize,
    },
    /// A kinematic chain of the model cannot be built.
    #[error(transparent)]
    Chain(#[from] crate::kinematics::ChainError),
}

/// Collapses a multi-line parser message to one line.
pub(crate) fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// A TOML parse error of `text` (from `origin`) as [`ConfigError::Toml`]: the line of its span
/// and the parser's message on one line.
pub(crate) fn toml_error(origin: &str, text: &str, e: &toml::de::Error) -> ConfigError {
    ConfigError::Toml {
        origin: origin.to_string(),
        line: e
            .span()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
            .unwrap_or(0),
        message: one_line(e.message()),
    }
}
