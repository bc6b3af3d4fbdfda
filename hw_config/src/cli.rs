//! The command line convention of the stack's binaries (the `rodyman` command and the
//! `rt_control`, `planner` and `perception` processes): a malformed command line is one line on
//! stderr, as every other bad input (DESIGN.md section 9), not clap's multi-line report.

use clap::error::ErrorKind;

/// What parsing a command line came to, short of the parsed arguments.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NotParsed {
    /// `--help` or `--version`: the text to print on stdout, and the program ends well.
    Shown(String),
    /// A malformed command line, in one line (clap's first line and the argument names clap
    /// lists under it), ending with a pointer to `--help`.
    Malformed(String),
}

/// Parses `argv` (the program name first) as `P`. A negative number is a value, not an unknown
/// flag: `--max-actions -1` is refused as an invalid value of `--max-actions`, and `--x -0.1`
/// reaches a flag that takes it.
pub fn parse_from<P, I, T>(argv: I) -> Result<P, NotParsed>
where
    P: clap::Parser,
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    P::command()
        .allow_negative_numbers(true)
        .try_get_matches_from(argv)
        .and_then(|mut m| P::from_arg_matches_mut(&mut m))
        .map_err(|e| match e.kind() {
            ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => NotParsed::Shown(e.to_string()),
            _ => NotParsed::Malformed(one_line(&e)),
        })
}

/// clap's error in one line: its first line, plus the indented lines right under it (the names
/// of missing arguments, which clap puts on their own lines).
pub fn one_line(e: &clap::Error) -> String {
    let msg = e.to_string();
    let mut lines = msg.lines();
    let first = lines
        .next()
        .unwrap_or("bad arguments")
        .trim_start_matches("error: ")
        .trim_end_matches(':');
    let detail: Vec<&str> = lines
        .take_while(|l| l.starts_with("  "))
        .map(str::trim)
        .collect();
    if detail.is_empty() {
        format!("{first} (see --help)")
    } else {
        format!("{first}: {} (see --help)", detail.join(", "))
    }
}

/// A process's command line from its arguments, for `main`: help and version are printed and
/// the process exits 0; a malformed command line is said in one line, `program: ...`, and the
/// process exits 2 (clap's code for it; every other bad input of the processes exits 1).
pub fn parse_or_exit<P: clap::Parser>(program: &str) -> P {
    match parse_from(std::env::args_os()) {
        Ok(p) => p,
        Err(NotParsed::Shown(text)) => {
            // Into a closed pipe (`--help | head -1`) there is nothing left to report.
            let _ = std::io::Write::write_all(&mut std::io::stdout(), text.as_bytes());
            std::process::exit(0)
        }
        Err(NotParsed::Malformed(line)) => {
            eprintln!("{program}: {line}");
            std::process::exit(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(clap::Parser, Debug, PartialEq)]
    struct Args {
        #[arg(long)]
        lut: String,
        #[arg(long)]
        target: String,
        #[arg(long, default_value_t = 12)]
        max_actions: usize,
        #[arg(long, default_value_t = 0.0)]
        x: f64,
    }

    fn parse(args: &[&str]) -> Result<Args, NotParsed> {
        parse_from(std::iter::once("planner").chain(args.iter().copied()))
    }

    fn malformed(args: &[&str]) -> String {
        match parse(args) {
            Err(NotParsed::Malformed(line)) => line,
            other => panic!("{args:?}: {other:?}"),
        }
    }

    #[test]
    fn a_well_formed_command_line_parses_negative_numbers_as_values() {
        let a = parse(&["--lut", "a.lut", "--target", "circle:0.2", "--x", "-0.1"]).unwrap();
        assert_eq!(a.lut, "a.lut");
        assert_eq!(a.x, -0.1);
        assert_eq!(a.max_actions, 12);
    }

    #[test]
    fn missing_arguments_are_named_on_one_line() {
        let line = malformed(&[]);
        assert!(!line.contains('\n'), "{line}");
        assert!(
            line.contains("--lut <LUT>") && line.contains("--target <TARGET>"),
            "{line}"
        );
        assert!(line.ends_with("(see --help)"), "{line}");
        assert!(!line.starts_with("error"), "{line}");
    }

    #[test]
    fn an_unknown_flag_and_a_bad_value_are_one_line_each() {
        let line = malformed(&["--lut", "a", "--target", "b", "--beam-width", "3"]);
        assert!(!line.contains('\n'), "{line}");
        assert!(line.contains("--beam-width"), "{line}");
        // Negative, so refused as a value of the flag and not as an unknown flag `-1`.
        let line = malformed(&["--lut", "a", "--target", "b", "--max-actions", "-1"]);
        assert!(!line.contains('\n'), "{line}");
        assert!(
            line.contains("invalid value '-1'") && line.contains("--max-actions"),
            "{line}"
        );
    }

    #[test]
    fn help_is_shown_not_refused() {
        match parse(&["--help"]) {
            Err(NotParsed::Shown(text)) => assert!(text.contains("--max-actions"), "{text}"),
            other => panic!("{other:?}"),
        }
    }
}
