//! excavator-dyn: how a hydraulic excavator oscillates and how close it comes to tipping.
//!
//! The crate is a pipeline, one module a stage (see ARCHITECTURE.md):
//!
//! request JSON → [`model`] (typed, validated, SI) → [`assembly`] (M, F, K) →
//! [`analysis`] (modes) → [`solutions`] (exact modal, direct implicit) → [`report`]
//! (indicators) → [`events`] / [`pipeline`] (the ordered event stream) → transport
//! ([`cli`], [`service`]).
//!
//! Numerics never see HTTP, JSON or async; the transport never does arithmetic.

pub mod analysis;
pub mod assembly;
pub mod budget;
pub mod cli;
pub mod critical;
pub mod error;
pub mod events;
pub mod examples;
pub mod linalg;
pub mod measure;
pub mod model;
pub mod pipeline;
pub mod problem;
pub mod report;
pub mod service;
pub mod solutions;
pub mod sparse;
pub mod sweep;
pub mod system;
pub mod web;

/// The version of the request/event contract. Echoed in every `run` event.
pub const SCHEMA_VERSION: &str = "1.0";
