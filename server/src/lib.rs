//! `corral-server`: everything with I/O — the `corral` binary's subcommands.
//!
//! # Layout
//! - [`simulate`]: `corral simulate` — headless trials from condition files, JSON lines,
//!   per-tick CSV and bird's-eye SVG plots.
//! - [`plot`]: the bird's-eye trajectory picture.
//! - [`trials`]: `--trials` range lists (`1,4-6`).

pub mod plot;
pub mod simulate;
pub mod trials;
