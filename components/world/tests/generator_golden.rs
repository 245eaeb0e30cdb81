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
    let digest = |split: Split| {
        let mut hash = 0xcbf2_9ce4_8422_2325;
        let mut per_category = Vec::new();
        for category in Category::ALL {
            let mut h = 0xcbf2_9ce4_8422_2325;
            for seed in 0..24 {
                let spec = generator.generate(category, split, seed);
                let json = serde_json::to_vec(&spec).expect("spec JSON");
                h = fnv1a(&json, h);
                hash = fnv1a(&json, hash);
            }
            per_category.push((category, h));
        }
        println!("{split:?}: {per_category:x?}\nall: {hash:#018x}");
        (hash, per_category)
    };
    let (test, per_category) = digest(Split::Test);
    assert_eq!(
        test, GOLDEN_TEST,
        "test split, per category: {per_category:x?}"
    );
    let (train, per_category) = digest(Split::Train);
    assert_eq!(
        train, GOLDEN_TRAIN,
        "train split, per category: {per_category:x?}"
    );
}

/// The digest of the test split's specs: unchanged since the test was written (2026-12-17), so
/// every evaluation on the test split since then ran on these objects.
const GOLDEN_TEST: u64 = 0x836a_a467_0aee_e769;

/// The digest of the train split's specs since 2026-12-25, when the held-out handle style
/// became one per category (`GeneratorConfig::held_out_handles`); storage furniture and ovens
/// kept theirs, so their train objects are the ones of 2026-12-17.
const GOLDEN_TRAIN: u64 = 0x3994_eff3_f215_557e;
