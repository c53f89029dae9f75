//! The log as files: export formats (tidy CSV/Parquet, the original Unity layout, JSON
//! lines), the codebook, tables, plots, and recordings imported back.
//!
//! May import: [`crate::db`], [`crate::core`]. Not axum, nor `runtime`/`http`/`cli`.

pub mod codebook;
pub mod export;
pub mod import;
pub mod plot;
pub mod table;
pub mod unity;
