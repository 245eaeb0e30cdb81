//! # parta-segmenter
//!
//! The `parta-segmenter` process (`perception/cloud` in, `perception/parts` out, see [`node`])
//! over `parta-model`'s inference API. The parts message is encoded with
//! [`parta_model::wire`], the codec the affordance process decodes with.

#![warn(missing_docs)]

pub mod node;
