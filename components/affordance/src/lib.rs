//! # parta-affordance
//!
//! The `parta-affordance` process (`perception/cloud` + `perception/parts` in,
//! `perception/affordance` out, see [`node`]) over `parta-model`'s inference API. The parts
//! message is decoded with [`parta_segmenter::wire`], the codec its producer encodes with.

pub mod node;
