// The wire types, generated from the Rust `corral-protocol` crate (do not redefine here):
// the WebSocket messages, and the JSON of the HTTP API.
export * from "./protocol/index";
export * from "./protocol/http";
