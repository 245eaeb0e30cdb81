//! `parta bench collect` measures trials on scenes something can open: every category's row
//! has successful trials (it had none for five categories while its trials covered only the
//! first point or two of a scene, and its scenes were closed handle-less objects).

use parta_collect::bench::{BenchConfig, bench_collect};

#[test]
fn every_category_row_of_the_collect_bench_has_successful_trials() {
    let report = bench_collect(&BenchConfig {
        trials: 200,
        threads: Some(2),
        ..BenchConfig::default()
    })
    .expect("bench");
    let categories = [
        "table",
        "dishwasher",
        "microwave",
        "oven",
        "refrigerator",
        "safe",
    ];
    for category in categories {
        let row = report
            .rows
            .iter()
            .find(|r| r.case.starts_with(&format!("{category}-")))
            .unwrap_or_else(|| panic!("no {category} row in\n{report}"));
        assert!(
            row.successes > 0,
            "{category}: no successful trial of {}\n{report}",
            row.trials
        );
    }
    let storage = report
        .rows
        .iter()
        .find(|r| r.case.starts_with("pull (storage_furniture"))
        .expect("storage pull row");
    assert!(storage.successes > 0, "{report}");
}
