//! The `corral` subcommands: `serve` (the composition root), `simulate`, `bot`, `netem`,
//! `export`, `import`, `backup`, `prune`, `admin`. The only layer that uses `anyhow`.
//!
//! May import every layer below.

pub mod admin;
pub mod backup;
pub mod bot;
pub mod export;
pub mod import;
pub mod netcode;
pub mod netem;
pub mod prune;
pub mod serve;
pub mod simulate;
