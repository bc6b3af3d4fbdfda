//! Runs the validation cases: `validate_cases coarse|fine [CASE...]`, one JSON line per case.
use dough_sim::validate::{run_case, Level, CASES};
fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let level = if a.first().map(String::as_str) == Some("fine") {
        Level::Fine
    } else {
        Level::Coarse
    };
    let names: Vec<String> = if a.len() > 1 {
        a[1..].to_vec()
    } else {
        CASES.iter().map(|s| s.to_string()).collect()
    };
    for n in names {
        match run_case(&n, level) {
            Some(Ok(r)) => println!("{}", serde_json::to_string(&r).unwrap()),
            Some(Err(e)) => println!("{n}: error {e}"),
            None => println!("{n}: unknown"),
        }
    }
}
