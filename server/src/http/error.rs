//! [`crate::Error`] as an HTTP answer: a status for its kind and the JSON body every
//! refusal has, `{"error": message, "code": code}` (`corral_protocol::http::ApiError`).

use crate::Error;
use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

impl Error {
    /// The HTTP status of this kind of failure.
    pub fn status(&self) -> StatusCode {
        match self {
            Error::Invalid(_) | Error::Format { .. } => StatusCode::BAD_REQUEST,
            Error::NotFound(_) => StatusCode::NOT_FOUND,
            Error::Conflict(_) => StatusCode::CONFLICT,
            Error::Forbidden(_) => StatusCode::FORBIDDEN,
            Error::TooMany { .. } => StatusCode::TOO_MANY_REQUESTS,
            Error::Db(_) => StatusCode::SERVICE_UNAVAILABLE,
            Error::Io { .. } => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

impl IntoResponse for Error {
    fn into_response(self) -> Response {
        let status = self.status();
        let message = match &self {
            // Logged here, once, with the cause; the caller may simply retry.
            Error::Db(e) => {
                tracing::warn!("database: {e}");
                format!("database: {e}; nothing was saved, try again")
            }
            Error::Io { .. } => {
                tracing::error!("{self}");
                self.to_string()
            }
            _ => self.to_string(),
        };
        let mut r = (status, Json(corral_protocol::http::ApiError::coded(self.code(), message))).into_response();
        if let Error::TooMany { retry_after_s, .. } = self {
            r.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(retry_after_s));
        }
        r
    }
}

/// [`IntoResponse::into_response`] as a function, for `map_err`.
pub fn response(e: Error) -> Response {
    e.into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn body(r: Response) -> serde_json::Value {
        let bytes = axum::body::to_bytes(r.into_body(), 1 << 16).await.unwrap();
        serde_json::from_slice(&bytes).unwrap()
    }

    #[tokio::test]
    async fn each_kind_has_its_status_and_code() {
        let cases = [
            (Error::invalid("bad"), StatusCode::BAD_REQUEST, "bad_request"),
            (Error::NotFound("no room 3".into()), StatusCode::NOT_FOUND, "not_found"),
            (Error::Conflict("full".into()), StatusCode::CONFLICT, "conflict"),
            (Error::Forbidden("no".into()), StatusCode::FORBIDDEN, "forbidden"),
            (Error::Db(sqlx::Error::PoolTimedOut), StatusCode::SERVICE_UNAVAILABLE, "try_again"),
        ];
        for (e, status, code) in cases {
            let msg = e.to_string();
            let r = e.into_response();
            assert_eq!(r.status(), status);
            let b = body(r).await;
            assert_eq!(b["code"], code);
            assert!(b["error"].as_str().unwrap().contains(msg.trim_start_matches("database: ")), "{b}");
        }
    }

    #[tokio::test]
    async fn too_many_says_when_to_retry() {
        let r = Error::TooMany { retry_after_s: 42, message: "slow down".into() }.into_response();
        assert_eq!(r.status(), StatusCode::TOO_MANY_REQUESTS);
        assert_eq!(r.headers()[header::RETRY_AFTER], "42");
        assert_eq!(body(r).await["error"], "slow down");
    }
}
