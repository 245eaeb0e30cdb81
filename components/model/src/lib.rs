//! parta's model library: pose fitting from NPCS ([`pose`]), neighbour indices in plain Rust
//! ([`knn`]), the candle networks ([`net`]) and their custom CPU ops ([`ops`]) of the part-aware affordance method
//! (`seed/paper.md` §3.1).
#![warn(missing_docs)]

pub mod infer;
pub mod invariance;
pub mod knn;
pub mod net;
pub mod ops;
pub mod pose;
pub mod rng;
pub mod train;
pub mod tuning;
