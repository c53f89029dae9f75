//! The `corral` binary run for real (CLI, SIGTERM, kill -9) and the fuzz-style decoder
//! tests, one module per file, in one test binary (one link instead of four).

mod crash;
mod fuzz;
mod sigterm;
mod simulate_cli;
