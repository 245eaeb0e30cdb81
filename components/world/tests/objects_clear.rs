//! Every generated object can be opened: no link starts inside another link or the floor, and
//! no door or drawer runs into the floor, the body or a neighbour anywhere in its range (the
//! links joined by a joint do not collide in the simulation, so an overlap there would go
//! unnoticed until it blocks a motion or makes a part snap shut).

use parta_world::{Category, Generator, GeneratorConfig, JointKind, Split, World, WorldConfig};

/// Objects per category and split.
const OBJECTS: u64 = 100;
/// Overlap that counts (m): fronts rest flush against the body, a zero-depth touch.
const TOLERANCE_M: f32 = 1e-3;
/// Positions checked across each joint's range, as fractions of it.
const RANGE_FRACTIONS: [f32; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];

fn objects() -> impl Iterator<Item = (Category, Split, u64)> {
    Category::ALL.into_iter().flat_map(|category| {
        [Split::Train, Split::Test]
            .into_iter()
            .flat_map(move |split| (0..OBJECTS).map(move |seed| (category, split, seed)))
    })
}

#[test]
fn no_generated_object_starts_in_penetration() {
    let generator = Generator::new(GeneratorConfig::default()).expect("generator");
    let mut checked = 0;
    let mut failures = Vec::new();
    for (category, split, seed) in objects() {
        let spec = generator.generate(category, split, seed);
        let world = World::from_spec(&spec, WorldConfig::default()).expect("world");
        let found = world.object_penetrations(TOLERANCE_M);
        if let Some(deepest) = found.first() {
            failures.push(format!(
                "{category:?} {split:?} seed {seed}: {} overlaps, deepest {deepest:?}",
                found.len()
            ));
        }
        checked += 1;
    }
    assert_eq!(checked, 7 * 2 * OBJECTS);
    assert!(
        failures.is_empty(),
        "{} of {checked} objects start in penetration:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn every_part_moves_through_its_range_clear_of_the_floor_and_its_neighbours() {
    let generator = Generator::new(GeneratorConfig::default()).expect("generator");
    let mut failures = Vec::new();
    let mut poses = 0;
    for (category, split, seed) in objects() {
        let spec = generator.generate(category, split, seed);
        let mut world = World::from_spec(&spec, WorldConfig::default()).expect("world");
        for link in 0..world.link_count() {
            let Some(joint) = world.link_joint(link) else {
                continue;
            };
            let initial = world.joint_position(link).expect("joint position");
            for fraction in RANGE_FRACTIONS {
                let q = joint.limits[0] + fraction * (joint.limits[1] - joint.limits[0]);
                world.set_joint_position(link, q).expect("set joint");
                poses += 1;
                let found = world.object_penetrations(TOLERANCE_M);
                if let Some(deepest) = found.first() {
                    let kind = match joint.kind {
                        JointKind::Revolute => "door",
                        JointKind::Prismatic => "drawer",
                    };
                    failures.push(format!(
                        "{category:?} {split:?} seed {seed}, {kind} link {link} at {fraction} \
                         of its range: {deepest:?}"
                    ));
                }
            }
            world
                .set_joint_position(link, initial)
                .expect("restore joint");
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {poses} part positions overlap something:\n{}",
        failures.len(),
        failures[..failures.len().min(40)].join("\n")
    );
}
