#!/usr/bin/env bash
# Longer run of the stable-Rust mutation fuzzer of every parser of outside input
# (tools/tests/fuzz_parsers.rs: LUT bytes, hardware-map TOML, URDF, CAN frame decoding,
# DoughState/target JSON). `cargo fuzz` needs nightly, which this machine cannot fetch; this
# harness runs on stable under `cargo test`.
#
#   FUZZ_ITERS=200000 tools/scripts/fuzz.sh            # iterations per target (default 200000)
#   FUZZ_SEED=42 tools/scripts/fuzz.sh fuzz_lut         # another seed, one target (test name filter)
#
# A panicking input is written to target/fuzz-crashes/TARGET-SEED-ITER.bin (and printed in hex
# when short); the exit code is non-zero when any target crashed or an input took over 2 s.
set -euo pipefail
cd "$(dirname "$0")/../.."
export FUZZ_ITERS=${FUZZ_ITERS:-200000}
export FUZZ_SEED=${FUZZ_SEED:-$((0x5EED0008))}
echo "fuzz: FUZZ_ITERS=$FUZZ_ITERS per target, FUZZ_SEED=$FUZZ_SEED" >&2
exec cargo test --release -p tools --test fuzz_parsers -- --nocapture --test-threads=2 "$@"
