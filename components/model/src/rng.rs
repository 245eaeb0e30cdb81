//! The seeded generator of RANSAC, weight initialisation and batches: [`parta_rng`]'s, seeded
//! with [`SplitMix64::new`].

pub use parta_rng::SplitMix64;
