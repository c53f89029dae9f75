//! End-to-end tests live in tests/tests/it/ (one binary).
