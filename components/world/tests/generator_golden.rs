//! The generator's output is part of the object format: an object seed in a report, a test or
//! a training shard names the same object for good, and the shipped weights were trained on
//! those objects. This pins every category × split × the first seeds to a digest of their
//! specs: a change to the draw order, a range or a layout shows here first.

use parta_world::{Category, Generator, GeneratorConfig, Split};

/// FNV-1a over the specs' JSON: stable, no dependency.
fn fnv1a(bytes: &[u8], mut hash: u64) -> u64 {
    for b in bytes {
        hash ^= u64::from(*b);
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
    hash
}

#[test]
fn generated_objects_are_the_objects_of_their_seeds() {
    let generator = Generator::new(GeneratorConfig::default()).expect("default config");
    let mut hash = 0xcbf2_9ce4_8422_2325;
    let mut per_category = Vec::new();
    for category in Category::ALL {
        let mut h = 0xcbf2_9ce4_8422_2325;
        for split in [Split::Train, Split::Test] {
            for seed in 0..24 {
                let spec = generator.generate(category, split, seed);
                let json = serde_json::to_vec(&spec).expect("spec JSON");
                h = fnv1a(&json, h);
                hash = fnv1a(&json, hash);
            }
        }
        per_category.push((category, h));
    }
    println!("{per_category:x?}\nall: {hash:#018x}");
    assert_eq!(hash, GOLDEN, "per category: {per_category:x?}");
}

/// The digest of the specs as generated when this test was written (2026-12-17, before the
/// generator was split into one function per category).
const GOLDEN: u64 = 0xd114_8aff_a760_0181;
