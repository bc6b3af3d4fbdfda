//! `rodyman`: the one command of the stack (DESIGN.md section 9). JSON goes to stdout, progress
//! and logs to stderr; a bad input exits non-zero with one clear line on stderr.

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    std::process::exit(tools::cli::main(&args));
}
