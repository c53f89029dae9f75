// The wire types, generated from the Rust `corral-protocol` crate (do not redefine here).
export * from "./protocol/index";
