//! The `corral` subcommands: `serve` (the composition root), `simulate`, `bot`, `netem`,
//! `export`, `import`, `admin`. The only layer that uses `anyhow`.
//!
//! May import every layer below.

pub mod admin;
pub mod bot;
pub mod export;
pub mod import;
pub mod netcode;
pub mod netem;
pub mod serve;
pub mod simulate;
