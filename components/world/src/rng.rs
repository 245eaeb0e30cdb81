//! The seeded generator of objects, views and trial points: [`parta_rng`]'s, seeded with
//! [`Rng::new_mixed`] (the generator is part of the object format's contract: a spec generated
//! from a seed is the same on every machine).

pub use parta_rng::SplitMix64 as Rng;
