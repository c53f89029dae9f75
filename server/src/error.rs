//! The crate's one error type. Every layer below `cli` returns [`Error`]; `cli` wraps it
//! in `anyhow` for the terminal, `http` turns it into a response (`http::error`): each
//! variant carries its status and a stable `code` the web client and scripts match on.

use std::fmt;

/// What went wrong, for a person (the message) and for a program (the kind).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The request or the file is malformed or out of bounds: 400 `bad_request`.
    #[error("{0}")]
    Invalid(String),
    /// No such thing (room, trial, study, link): 404 `not_found`.
    #[error("{0}")]
    NotFound(String),
    /// It exists but is in another state (already finished, full, taken): 409 `conflict`.
    #[error("{0}")]
    Conflict(String),
    /// Not allowed for this caller: 403 `forbidden`.
    #[error("{0}")]
    Forbidden(String),
    /// Over a rate or capacity limit; retry after this many seconds: 429 `too_many`.
    #[error("{message}")]
    TooMany { retry_after_s: u64, message: String },
    /// The database refused or failed: 503 `try_again` (nothing was half-written: every
    /// write that can fail halfway is one transaction).
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    /// A file could not be read or written.
    #[error("{context}: {source}")]
    Io { context: String, source: std::io::Error },
    /// A file's contents could not be encoded or decoded (CSV, JSON, Parquet, SVG).
    #[error("{context}: {message}")]
    Format { context: String, message: String },
}

/// The crate's result.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A malformed request or file.
    pub fn invalid(msg: impl fmt::Display) -> Self {
        Error::Invalid(msg.to_string())
    }

    /// An I/O failure on `context` (a path, usually).
    pub fn io(context: impl fmt::Display, source: std::io::Error) -> Self {
        Error::Io { context: context.to_string(), source }
    }

    /// An encoding or decoding failure on `context`.
    pub fn format(context: impl fmt::Display, message: impl fmt::Display) -> Self {
        Error::Format { context: context.to_string(), message: message.to_string() }
    }

    /// The stable code a client matches on (one of the protocol's, so the web client's
    /// generated `RefusalCode` names it).
    pub fn code(&self) -> corral_protocol::http::RefusalCode {
        use corral_protocol::http::RefusalCode;
        match self {
            Error::Invalid(_) => RefusalCode::BadRequest,
            Error::NotFound(_) => RefusalCode::NotFound,
            Error::Conflict(_) => RefusalCode::Conflict,
            Error::Forbidden(_) => RefusalCode::Forbidden,
            Error::TooMany { .. } => RefusalCode::TooMany,
            Error::Db(_) => RefusalCode::TryAgain,
            Error::Io { .. } | Error::Format { .. } => RefusalCode::Internal,
        }
    }
}

/// Adds context to I/O and encoding failures, like `anyhow::Context` but typed.
pub trait Context<T> {
    /// On failure, says what was being done (a path, a table).
    fn context(self, what: impl fmt::Display) -> Result<T>;
}

impl<T> Context<T> for std::result::Result<T, std::io::Error> {
    fn context(self, what: impl fmt::Display) -> Result<T> {
        self.map_err(|e| Error::io(what, e))
    }
}

/// A Parquet file that could not be written: [`Error::Format`].
impl<T> Context<T> for std::result::Result<T, parquet::errors::ParquetError> {
    fn context(self, what: impl fmt::Display) -> Result<T> {
        self.map_err(|e| Error::format(what, e))
    }
}

/// JSON that could not be encoded or decoded (or written: its I/O failures too):
/// [`Error::Format`].
impl<T> Context<T> for std::result::Result<T, serde_json::Error> {
    fn context(self, what: impl fmt::Display) -> Result<T> {
        self.map_err(|e| Error::format(what, e))
    }
}
