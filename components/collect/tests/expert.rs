//! The scripted expert opens what the objects pose: the upper bound every evaluation reports
//! must itself be high, or the objects (or the gripper, or the physics) are broken.

use parta_collect::expert::{
    ExpertConfig, ExpertJob, ExpertStatus, TaskKind, episode_tasks, open_part, run_expert_batch,
};
use parta_world::{Category, Generator, GeneratorConfig, Split, World, WorldConfig};

/// Objects per category and split: 5 × 7 × 2 = 70 episodes, about 10 s of one core.
const OBJECTS: u64 = 5;

#[test]
fn the_expert_opens_the_tasks_of_every_category_and_split() {
    let jobs: Vec<ExpertJob> = [Split::Train, Split::Test]
        .into_iter()
        .flat_map(|split| {
            Category::ALL.into_iter().flat_map(move |category| {
                (0..OBJECTS).map(move |seed| ExpertJob {
                    category,
                    split,
                    seed,
                })
            })
        })
        .collect();
    let cfg = ExpertConfig::default();
    let results = run_expert_batch(&jobs, &cfg, Some(2), |_| {}).expect("batch");
    assert_eq!(results.len(), jobs.len());
    let (mut episodes, mut opened) = (0, 0);
    let mut failures = Vec::new();
    for r in &results {
        if r.episode.tasks.is_empty() {
            assert!(r.episode.attempts.is_empty(), "{r:?}");
            continue;
        }
        episodes += 1;
        if r.episode.success {
            opened += 1;
            let last = r.episode.attempts.last().expect("an attempt");
            assert_eq!(last.status, ExpertStatus::Opened, "{r:?}");
            assert!(last.final_fraction >= cfg.success_fraction, "{r:?}");
        } else {
            failures.push(format!("{:?}: {:?}", r.job, r.episode.attempts));
        }
    }
    // Measured on main: every one of these episodes opens (docs/results.md has 40 objects per
    // category and split); a few handle-less objects have no task.
    assert!(episodes >= 40, "only {episodes} of 70 objects pose a task");
    assert!(
        opened * 100 >= episodes * 95,
        "the expert opened {opened} of {episodes}:\n{}",
        failures.join("\n")
    );
    // The same jobs on one thread give the same episodes: each is a function of its object.
    let again = run_expert_batch(&jobs[..6], &cfg, Some(1), |_| {}).expect("batch");
    assert_eq!(again, results[..6]);
}

#[test]
fn a_handle_pull_opens_a_door_and_the_task_list_skips_open_parts() {
    let generator = Generator::new(GeneratorConfig::default()).expect("generator");
    let cfg = ExpertConfig::default();
    // A microwave with a handle (train seed 1: a bar on a side-hinged door).
    let spec = generator.generate(Category::Microwave, Split::Train, 1);
    let mut world = World::from_spec(&spec, WorldConfig::default()).expect("world");
    let tasks = episode_tasks(&world, &cfg);
    let task = tasks
        .iter()
        .find(|t| matches!(t.kind, TaskKind::Handle { .. }))
        .copied()
        .expect("a handle task");
    let before = world.part_open_fraction(task.part).expect("fraction");
    let attempt = open_part(&mut world, &task, &cfg).expect("attempt");
    assert_eq!(attempt.status, ExpertStatus::Opened, "{attempt:?}");
    assert!(attempt.final_fraction >= 0.5 && attempt.final_fraction > before + 0.3);
    // Open now: no longer a task.
    assert!(
        episode_tasks(&world, &cfg)
            .iter()
            .all(|t| t.part != task.part),
        "an open part is no task"
    );
}
