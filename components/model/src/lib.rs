//! parta's model library: pose fitting from NPCS ([`pose`]), neighbour indices in plain Rust
//! ([`knn`]), the candle networks ([`net`]) of the part-aware affordance method
//! (`seed/paper.md` §3.1), their custom CPU ops ([`ops`]) and the process settings they run
//! best with ([`tuning`]); the `perception/parts` codec ([`wire`]) and the weights and settings
//! handling ([`setup`]) that the perception processes and the in-process evaluation share.
#![warn(missing_docs)]

pub mod infer;
pub mod invariance;
pub mod knn;
pub mod net;
pub mod ops;
pub mod pose;
pub mod rng;
pub mod setup;
pub mod train;
pub mod tuning;
pub mod wire;
