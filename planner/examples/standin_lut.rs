//! Writes a LUT built with the analytic stand-in model (TEST FIXTURE, not physics) for trying
//! the planner before the SPH LUT exists:
//! `cargo run --release -p planner --features test-fixture --example standin_lut -- OUT.lut [STATES]`.

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(out) = args.get(1) else {
        eprintln!("usage: standin_lut OUT.lut [STATES]");
        std::process::exit(2);
    };
    let states = match args.get(2).map(|s| s.parse::<usize>()) {
        None => 400,
        Some(Ok(n)) => n,
        Some(Err(_)) => {
            eprintln!("standin_lut: STATES must be a number");
            std::process::exit(2);
        }
    };
    let ball = hw_config::dough::DoughShape::ball(300e-6, 36);
    let lut = planner::standin::lut(&ball, states, &planner::lut::ActionGrid::default());
    if let Err(e) = lut.write(out) {
        eprintln!("standin_lut: {e}");
        std::process::exit(1);
    }
    eprintln!(
        "{} states, {} transitions -> {out}",
        lut.states.len(),
        lut.transitions.len()
    );
}
